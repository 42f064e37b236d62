"""The hangar floor: level the odometry frame on it at the first sweep, then keep it as a plane.

Odometry starts from the flight controller's pose, so the whole trajectory inherits the FC's tilt
error at that moment (a gravity-aided filter: ~0.2°, i.e. 7 cm at 20 m from the start). The first
sweep sees the floor below the drone with thousands of points; the floor's normal, fitted to
them, gives the tilt to ~0.01–0.025° (range noise, and RO's attitude drift over the sweep's
second), and the rotation that makes it vertical — about the drone's position, keeping the FC's
yaw and position — becomes the first correction. The floor's height comes from the sweep's first
scans (:func:`floor_at_start`); after the flight, ``tam process`` re-levels on the floor every
sweep saw (:mod:`agent.odometry.floor_hindsight`).

This assumes a level floor (hangar floors are flat; a drainage slope of s % would tilt the frame
by 0.57·s°): ``leveling.enabled: false`` keeps the FC's attitude. If no floor is found (too few
points, a tilt beyond ``max_tilt_deg``, a rough fit) the FC's attitude is kept and logged.

The floor found at the start is then a plane every later sweep's floor points are matched to
(:class:`FloorPlane`, ``leveling.floor_constraint``) beside the keyframes: a landmark that never
drifts, so height, roll and pitch stay anchored however far the drone flies from the start.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from agent.odometry.config import LevelingConfig
from agent.odometry.correspondences import Geometry

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

FLOOR_BAND_M = (0.25, 0.08, 0.04)
"""Half-widths of the inlier band around the plane, one per refit (m)."""
FLOOR_LAYER_BIN_M = 0.05
"""Height histogram bin for the first guess of the floor height (m)."""


@dataclass(frozen=True, slots=True)
class FloorPlane:
    """The floor ``normal·p + offset_m = 0`` (``odom``, normal up) as a plane target."""

    normal: FloatArray
    offset_m: float
    band_m: float
    """Query points within this distance of the plane are matched to it."""

    def moved(self, C: FloatArray) -> FloorPlane:
        """The same plane after the rigid motion ``C`` (4×4) of the frame."""
        normal = C[:3, :3] @ self.normal
        point = C[:3, :3] @ (-self.offset_m * self.normal) + C[:3, 3]
        return FloorPlane(normal, -float(normal @ point), self.band_m)

    def fit_planes(self, query: FloatArray, k: int, max_distance_m: float) -> Geometry:
        """Every query point within the band: matched to its foot on the plane."""
        del k
        distance = query @ self.normal + self.offset_m
        index = np.flatnonzero(np.abs(distance) < min(self.band_m, max_distance_m))
        centre = query[index] - distance[index, None] * self.normal
        return Geometry(index, centre, np.broadcast_to(self.normal, (index.size, 3)).copy())


def tilt_deg(normal_up: FloatArray) -> float:
    """Angle (°) between a unit upward normal and +z."""
    return float(np.degrees(np.arccos(np.clip(normal_up[2], -1.0, 1.0))))


def fit_floor(
    points_odom: FloatArray, drone_xyz: FloatArray, config: LevelingConfig
) -> FloorPlane | None:
    """The floor below the drone (normal up), or None if there is no clear floor."""
    below = points_odom[:, 2] < drone_xyz[2] - config.min_height_m
    near = np.hypot(*(points_odom[:, :2] - drone_xyz[:2]).T) < config.max_radius_m
    candidates = points_odom[below & near]
    if len(candidates) < config.min_points:
        return None
    # The floor is the lowest dense layer: the first height bin holding a good share of points.
    z = candidates[:, 2]
    edges = np.arange(z.min(), z.max() + 2 * FLOOR_LAYER_BIN_M, FLOOR_LAYER_BIN_M)
    counts, edges = np.histogram(z, edges)
    dense = np.flatnonzero(counts >= max(config.min_points // 10, 1))
    if dense.size == 0:
        return None
    z_floor = 0.5 * (edges[dense[0]] + edges[dense[0] + 1])
    normal, offset = np.array([0.0, 0.0, 1.0]), -z_floor
    for band_m in FLOOR_BAND_M:
        inliers = candidates[np.abs(candidates @ normal + offset) < band_m]
        if len(inliers) < config.min_points:
            return None
        centroid = inliers.mean(axis=0)
        _, _, vt = np.linalg.svd(inliers - centroid, full_matrices=False)
        normal = vt[2] if vt[2, 2] > 0 else -vt[2]
        offset = -float(normal @ centroid)
    rms_m = float(np.sqrt(np.mean((inliers @ normal + offset) ** 2)))
    tilt = tilt_deg(normal)
    if tilt > config.max_tilt_deg or rms_m > config.max_rms_m:
        logger.info("no level floor (tilt %.2f°, rms %.3f m): FC attitude kept", tilt, rms_m)
        return None
    return FloorPlane(normal, offset, config.floor_band_m)


START_BAND_M = 0.05
"""First-scan points this close to the fitted floor set its height."""
START_MIN_POINTS = 30
"""Fewer: the whole sweep's height is kept."""


def floor_at_start(floor: FloorPlane, first_scans_odom: FloatArray) -> FloorPlane:
    """``floor`` moved along its normal onto the points of the sweep's first scans: a sweep's
    poses are RO's, whose height is a barometer that random-walks ~1 cm/√s, so a whole second
    of floor puts the floor (and every later height) off by the walk's mean, ~0.6 cm; the first
    0.2 s, by a third of that. Unchanged if those scans see too little of it."""
    points = first_scans_odom[np.all(np.isfinite(first_scans_odom), axis=1)]
    distance = points @ floor.normal + floor.offset_m
    near = np.abs(distance) < START_BAND_M
    if np.count_nonzero(near) < START_MIN_POINTS:
        return floor
    return FloorPlane(floor.normal, floor.offset_m - float(np.median(distance[near])), floor.band_m)


def leveling_correction(
    normal_up: FloatArray, pivot_xyz: FloatArray, R_odom_base: FloatArray | None = None
) -> FloatArray:
    """4×4 rotation about ``pivot_xyz`` taking ``normal_up`` to +z.

    With the drone's attitude ``R_odom_base`` it keeps the heading of the drone's nose (base_link
    x projected on the floor): the FC's yaw, which leveling must not change. An attitude filter's
    tilt error is a roll/pitch error of the body, so on a pitched drone (3–4° while it
    accelerates) the shortest arc, which has no vertical component in ``odom``, would turn the
    nose by tilt error × sin(pitch): 0.02° for 0.3° at 3.6°, 1.4 cm at 40 m. Without an attitude:
    the shortest arc.
    """
    axis = np.cross(normal_up, [0.0, 0.0, 1.0])
    angle = float(np.arctan2(np.linalg.norm(axis), normal_up[2]))
    norm = np.linalg.norm(axis)
    R = Rotation.from_rotvec(axis / norm * angle).as_matrix() if norm > 0 else np.eye(3)
    if R_odom_base is not None:
        nose, nose_level = R_odom_base[:, 0], R @ R_odom_base[:, 0]
        turned = np.arctan2(nose_level[1], nose_level[0]) - np.arctan2(nose[1], nose[0])
        R = Rotation.from_rotvec([0.0, 0.0, -turned]).as_matrix() @ R
    C = np.eye(4)
    C[:3, :3] = R
    C[:3, 3] = pivot_xyz - R @ pivot_xyz
    return C
