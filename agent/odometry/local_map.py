"""A bounded local map of earlier corrected sweeps: voxel-downsampled corner and surface clouds in
``odom``, cropped to a cube around the drone, for sweep-to-map refinement."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from agent.odometry.config import MappingConfig
from agent.odometry.correspondences import TargetCloud
from agent.odometry.voxel import voxel_downsample, voxel_keys

FloatArray = npt.NDArray[np.float64]


class _VoxelCloud:
    """Points with at most one per voxel; newer points do not displace older ones (the map is
    anchored by what was seen first, so revisits snap to it)."""

    def __init__(self, voxel_m: float) -> None:
        self.voxel_m = voxel_m
        self.points: FloatArray = np.empty((0, 3))
        self._keys = np.empty(0, dtype=np.int64)

    def insert(self, points: FloatArray) -> None:
        pts = voxel_downsample(points, self.voxel_m)
        keys = voxel_keys(pts, self.voxel_m)
        new = ~np.isin(keys, self._keys)
        self.points = np.concatenate([self.points, pts[new]])
        self._keys = np.concatenate([self._keys, keys[new]])

    def crop(self, centre: FloatArray, half_side_m: float, max_points: int) -> None:
        inside = np.all(np.abs(self.points - centre) <= half_side_m, axis=1)
        if max_points and np.count_nonzero(inside) > max_points:
            dist = np.max(np.abs(self.points - centre), axis=1)
            inside &= dist <= np.partition(dist[inside], max_points - 1)[max_points - 1]
        self.points, self._keys = self.points[inside], self._keys[inside]


class LocalMap:
    """Corner and surface maps; :meth:`targets` gives KD-tree clouds for matching."""

    def __init__(self, config: MappingConfig) -> None:
        self.config = config
        self.corners = _VoxelCloud(config.voxel_corner_m)
        self.surfaces = _VoxelCloud(config.voxel_surface_m)
        self._targets: tuple[TargetCloud, TargetCloud] | None = None

    def __len__(self) -> int:
        return len(self.corners.points) + len(self.surfaces.points)

    def insert(
        self, corners_odom: FloatArray, surfaces_odom: FloatArray, centre: FloatArray
    ) -> None:
        self.corners.insert(corners_odom)
        self.surfaces.insert(surfaces_odom)
        half = self.config.radius_m
        self.corners.crop(centre, half, self.config.max_points // 2)
        self.surfaces.crop(centre, half, self.config.max_points // 2)
        self._targets = None

    def targets(self) -> tuple[TargetCloud, TargetCloud]:
        if self._targets is None:
            self._targets = (TargetCloud(self.corners.points), TargetCloud(self.surfaces.points))
        return self._targets
