"""A shaded picture of the simulated hangar from a camera pose, by ray casting (vectorised).

One ray per pixel centre through :meth:`agent.sim.world.World.cast`; surface normals come from
the depth image (cross product of neighbouring hit points), shading is Lambert under a light
from above plus a headlight, the floor is checkered so motion shows, and distance fog fades far
surfaces. Optional marker spheres (bright red) let tests find a known odom point in the image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agent.sim.primitives import FloatArray, Spheres
from agent.sim.world import MATERIAL_GLOSSY, World
from shared import camera, se3

RGBImage = npt.NDArray[np.uint8]

MATERIAL_MARKER = 9
"""Material id of the optional marker spheres (not used by the world)."""
MATTE_RGB = np.array([0.72, 0.70, 0.66])
GLOSSY_RGB = np.array([0.92, 0.94, 0.98])
FLOOR_DARK_RGB = np.array([0.45, 0.45, 0.47])
MARKER_RGB = np.array([1.0, 0.05, 0.05])
_PALETTE = np.stack([MATTE_RGB, GLOSSY_RGB, FLOOR_DARK_RGB, MARKER_RGB])
"""Albedo by shade index: matte, glossy, dark floor tile, marker."""
SKY_RGB = np.array([0.55, 0.62, 0.70])
FOG_RGB = np.array([0.60, 0.62, 0.66])
FOG_DISTANCE_M = 60.0
"""Fog blends in as 1 − exp(−range / this)."""
FLOOR_TILE_M = 2.0
FLOOR_Z_M = 1e-3
"""Hits below this height are the floor (checkered)."""
LIGHT_DIRECTION = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])
"""Towards the (overhead) light, odom."""
CAST_BAND_RAYS = 12_800
"""Rays cast per call (20 rows of 640 px)."""
AMBIENT = 0.30
OVERHEAD_WEIGHT = 0.45
HEADLIGHT_WEIGHT = 0.35


@dataclass(frozen=True)
class Marker:
    """A bright sphere at ``centre_odom`` (m) of radius ``radius_m``, drawn over the world."""

    centre_odom: tuple[float, float, float]
    radius_m: float = 0.3


class HangarRenderer:
    """Renders ``world`` through a pinhole camera; the ray directions are computed once."""

    def __init__(
        self,
        world: World,
        intrinsics: camera.PinholeIntrinsics,
        markers: tuple[Marker, ...] = (),
    ) -> None:
        self.world = world
        self.intrinsics = intrinsics
        self.markers = markers
        self._rays_camera = camera.pixel_rays(intrinsics)

    def render(self, T_odom_camera: npt.ArrayLike, time_s: float = 0.0) -> RGBImage:
        """The picture (H, W, 3) uint8 seen from ``T_odom_camera`` (OpenCV optical frame) with
        walkers where they are at ``time_s`` (s since the simulation start)."""
        T = np.asarray(T_odom_camera, dtype=np.float64)
        h, w = self.intrinsics.height, self.intrinsics.width
        directions = np.einsum("nk,jk->nj", self._rays_camera, T[:3, :3])  # R @ ray, fast
        origins = np.broadcast_to(T[:3, 3], directions.shape)
        ranges, material = self._cast(origins, directions, time_s)
        ranges, material = self._cast_markers(origins, directions, ranges, material)
        hit = np.isfinite(ranges)
        points = origins + directions * np.where(hit, ranges, 0.0)[:, None]
        normals = _depth_normals(points.reshape(h, w, 3), hit.reshape(h, w)).reshape(-1, 3)
        cos_view = np.einsum("nk,nk->n", normals, directions)
        flip = np.where(cos_view > 0.0, -1.0, 1.0)  # normals towards the camera
        overhead = np.clip(flip * np.einsum("nk,k->n", normals, LIGHT_DIRECTION), 0.0, 1.0)
        headlight = np.clip(-flip * cos_view, 0.0, 1.0)
        light = AMBIENT + OVERHEAD_WEIGHT * overhead + HEADLIGHT_WEIGHT * headlight
        shade = np.where(material == MATERIAL_GLOSSY, 1, 0).astype(np.intp)  # palette index
        floor = hit & (points[:, 2] < FLOOR_Z_M)
        tiles = np.floor(points[floor, 0] / FLOOR_TILE_M) + np.floor(
            points[floor, 1] / FLOOR_TILE_M
        )
        shade[np.flatnonzero(floor)[tiles % 2 == 0]] = 2
        marker = material == MATERIAL_MARKER
        shade[marker] = 3
        light[marker] = 0.6 + 0.4 * headlight[marker]
        fog = np.where(hit, -np.expm1(-np.where(hit, ranges, 0.0) / FOG_DISTANCE_M), 1.0)
        rgb = _PALETTE[shade] * (light * (1.0 - fog))[:, None] + FOG_RGB * fog[:, None]
        rgb[~hit] = SKY_RGB
        return np.asarray(np.clip(rgb * 255.0 + 0.5, 0, 255).astype(np.uint8).reshape(h, w, 3))

    def _cast(
        self, origins: FloatArray, directions: FloatArray, time_s: float
    ) -> tuple[FloatArray, npt.NDArray[np.int8]]:
        """The world cast in bands of rows (smaller temporaries: ~25 % faster than at once)."""
        n = directions.shape[0]
        parts = [
            self.world.cast(origins[i : i + CAST_BAND_RAYS], directions[i : i + CAST_BAND_RAYS],
                            np.full(min(CAST_BAND_RAYS, n - i), time_s))
            for i in range(0, n, CAST_BAND_RAYS)
        ]  # fmt: skip
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

    def _cast_markers(
        self,
        origins: FloatArray,
        directions: FloatArray,
        ranges: FloatArray,
        material: npt.NDArray[np.int8],
    ) -> tuple[FloatArray, npt.NDArray[np.int8]]:
        if not self.markers:
            return ranges, material
        spheres = Spheres(
            np.array([m.centre_odom for m in self.markers], dtype=np.float64),
            np.array([m.radius_m for m in self.markers], dtype=np.float64),
        )
        marker_range, _ = spheres.cast(np.ascontiguousarray(origins), directions)
        nearer = marker_range < ranges
        return np.where(nearer, marker_range, ranges), np.where(nearer, MATERIAL_MARKER, material)


def _depth_normals(points: FloatArray, valid: npt.NDArray[np.bool_]) -> FloatArray:
    """Unit normals (H, W, 3) from the hit points (H, W, 3) by central differences, one-sided at
    the borders; pixels without a hit get +z."""
    du = np.zeros_like(points)
    dv = np.zeros_like(points)
    du[:, 1:-1] = points[:, 2:] - points[:, :-2]
    du[:, 0], du[:, -1] = points[:, 1] - points[:, 0], points[:, -1] - points[:, -2]
    dv[1:-1] = points[2:] - points[:-2]
    dv[0], dv[-1] = points[1] - points[0], points[-1] - points[-2]
    n = np.cross(du, dv)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    good = valid[..., None] & (norm > 0.0)
    return np.where(good, n / np.where(norm > 0.0, norm, 1.0), [0.0, 0.0, 1.0])


def T_odom_camera_at(T_odom_base: npt.ArrayLike, T_base_camera: npt.ArrayLike) -> FloatArray:
    """Camera pose in odom from the drone pose and the mount."""
    return se3.compose(T_odom_base, T_base_camera)


MARKER_MIN_RED = 150
MARKER_MAX_GREEN_BLUE = 60


def find_marker_px(rgb: RGBImage) -> tuple[float, float] | None:
    """Centroid ``(u, v)`` (pixel-corner convention, :mod:`shared.camera`) of the marker-red
    pixels of an image (e.g. a decoded JPEG), or None if there are none."""
    image = np.asarray(rgb).astype(np.int16)
    red = (
        (image[..., 0] >= MARKER_MIN_RED)
        & (image[..., 1] <= MARKER_MAX_GREEN_BLUE)
        & (image[..., 2] <= MARKER_MAX_GREEN_BLUE)
    )
    rows, cols = np.nonzero(red)
    if rows.size == 0:
        return None
    return float(cols.mean() + 0.5), float(rows.mean() + 0.5)
