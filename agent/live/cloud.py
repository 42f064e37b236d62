"""``/tam/sweep`` clouds: voxel downsampling to the bandwidth budget (the message layout is
:mod:`shared.pointcloud`)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from shared.voxel import voxel_centroids

FloatArray = npt.NDArray[np.float64]

SWEEP_VOXEL_M = 0.3
"""Voxel side of the streamed sweep (one centroid per voxel)."""
MAX_SWEEP_POINTS = 12_000
"""12 000 points × 12 B = 144 kB per 1 Hz sweep: the sweep's share of the 250 kB/s budget."""


def downsample_sweep(
    points_odom: FloatArray, voxel_m: float = SWEEP_VOXEL_M, max_points: int = MAX_SWEEP_POINTS
) -> FloatArray:
    """Voxel centroids, then an even stride if still above ``max_points``."""
    pts = voxel_centroids(np.asarray(points_odom, dtype=np.float64).reshape(-1, 3), voxel_m)
    if len(pts) > max_points:
        pts = pts[np.linspace(0, len(pts) - 1, max_points).astype(np.int64)]
    return pts
