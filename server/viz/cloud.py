"""Point clouds for the 3D view: height colours and a bounded voxel map."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from shared.voxel import voxel_keys

FloatArray = npt.NDArray[np.float32]

MAP_VOXEL_M = 0.10
"""Starting edge of the accumulated map's voxels (m); doubled whenever the map is full."""
MAP_MAX_POINTS = 300_000
"""Upper bound on map points sent to the browser (float32 → 3.6 MB)."""
HEIGHT_COLOUR_SPAN_M = 6.0
"""A height change of this much walks the whole colour ramp (hangar floor to roof)."""


def height_colours(points_odom: FloatArray) -> npt.NDArray[np.uint8]:
    """RGB per point from its height (blue low → green → red high), relative to the lowest."""
    if len(points_odom) == 0:
        return np.zeros((0, 3), np.uint8)
    z = points_odom[:, 2]
    u = np.clip((z - z.min()) / HEIGHT_COLOUR_SPAN_M, 0.0, 1.0)
    r = np.clip(2.0 * u - 0.5, 0.0, 1.0)
    g = 1.0 - np.abs(2.0 * u - 1.0)
    b = np.clip(1.0 - 2.0 * u + 0.5, 0.0, 1.0)
    return (np.stack([r, g, b], axis=1) * 255.0).astype(np.uint8)


class VoxelMap:
    """Accumulated map: one point per voxel, first come kept; coarsens to stay bounded."""

    def __init__(self, voxel_m: float = MAP_VOXEL_M, max_points: int = MAP_MAX_POINTS) -> None:
        self.voxel_m = voxel_m
        self.max_points = max_points
        self.points_odom: FloatArray = np.zeros((0, 3), np.float32)
        self._keys: npt.NDArray[np.int64] = np.zeros(0, np.int64)

    def __len__(self) -> int:
        return len(self.points_odom)

    def add(self, points_odom: FloatArray) -> None:
        """Insert points; voxels already occupied keep their point."""
        if len(points_odom) == 0:
            return
        keys = voxel_keys(points_odom, self.voxel_m)
        keys, first = np.unique(keys, return_index=True)
        fresh = ~np.isin(keys, self._keys, assume_unique=True)
        self.points_odom = np.concatenate([self.points_odom, points_odom[first[fresh]]])
        self._keys = np.concatenate([self._keys, keys[fresh]])
        while len(self.points_odom) > self.max_points:
            self._coarsen()

    def _coarsen(self) -> None:
        self.voxel_m *= 2.0
        keys = voxel_keys(self.points_odom, self.voxel_m)
        keys, first = np.unique(keys, return_index=True)
        first.sort()
        self.points_odom = self.points_odom[first]
        self._keys = voxel_keys(self.points_odom, self.voxel_m)
