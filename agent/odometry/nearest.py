"""Nearest-neighbour search over a fixed point set (the KD tree every correspondence search uses).

pykdtree rather than scipy's cKDTree: on the sweeps the odometry matches (2-3 k query points
against ~12 k target points) it builds ~3.5× and queries ~2× faster on one core, with the same
neighbours (bench/kdtree.py). Its queries use OpenMP threads where more than one core is free.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from pykdtree.kdtree import KDTree

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


class NearestTree:
    """A KD tree over ``points (N, 3)``; :meth:`query` answers like ``cKDTree.query``."""

    def __init__(self, points: FloatArray) -> None:
        self.points = np.ascontiguousarray(points, dtype=np.float64)
        self._tree = KDTree(self.points) if len(self.points) else None

    def __len__(self) -> int:
        return len(self.points)

    def query(
        self, query: FloatArray, k: int, max_distance_m: float
    ) -> tuple[FloatArray, IntArray]:
        """Distances and indices of the ``k`` nearest points within ``max_distance_m`` of each
        query point, nearest first: ``(M,)`` for ``k == 1``, else ``(M, k)``; a neighbour not
        found has distance ``inf`` and index ``len(self)``."""
        q = np.ascontiguousarray(query, dtype=np.float64)
        if self._tree is None or len(q) == 0:
            shape = (len(q),) if k == 1 else (len(q), k)
            return np.full(shape, np.inf), np.full(shape, len(self), dtype=np.int64)
        dist, idx = self._tree.query(q, k=k, distance_upper_bound=max_distance_m)
        return dist, idx.astype(np.int64)
