"""Voxel grids (pure numpy, for odometry, streaming and the 3D view): one point per occupied
voxel (the first seen, or the centroid)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def voxel_keys(points: npt.NDArray[np.floating], voxel_m: float) -> IntArray:
    """Integer voxel coordinates packed into one int64 per point (21 bits per axis: ±100 km at
    10 cm; farther points share the edge voxels)."""
    ijk = np.clip(np.floor(points / voxel_m).astype(np.int64) + (1 << 20), 0, (1 << 21) - 1)
    return (ijk[:, 0] << 42) | (ijk[:, 1] << 21) | ijk[:, 2]


def voxel_downsample(points: FloatArray, voxel_m: float) -> FloatArray:
    """Keep the first point of every occupied voxel of side ``voxel_m``."""
    return points[voxel_first_indices(points, voxel_m)]


def voxel_centroids(points: FloatArray, voxel_m: float) -> FloatArray:
    """Centroid of the points in every occupied voxel (used for streamed/visualised clouds)."""
    if len(points) == 0:
        return points
    _, inverse, counts = np.unique(
        voxel_keys(points, voxel_m), return_inverse=True, return_counts=True
    )
    sums = np.zeros((counts.size, 3))
    np.add.at(sums, inverse, points)
    return sums / counts[:, None]


def voxel_first_indices(points: FloatArray, voxel_m: float) -> IntArray:
    """Indices (sorted) of the first point in every occupied voxel."""
    if len(points) == 0 or voxel_m <= 0:
        return np.arange(len(points))
    _, first = np.unique(voxel_keys(points, voxel_m), return_index=True)
    return np.sort(first)
