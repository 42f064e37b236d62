"""Correspondences of feature points to a target cloud: corner → line, surface → plane.

Lines and planes are fitted to the k nearest target points (principal axes of their scatter),
which needs no scan-line bookkeeping and rejects neighbourhoods that are not line- or plane-like.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from agent.odometry.nearest import NearestTree

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

LINE_EIGEN_RATIO = 3.0
"""A neighbourhood is a line when its largest scatter eigenvalue is this many times the next."""
PLANE_EIGEN_RATIO = 0.1
"""A neighbourhood is a plane when its smallest eigenvalue is below this fraction of the middle."""
MAX_PLANE_THICKNESS_M = 0.02
"""...and its scatter along the normal is below this (not an edge or a strongly curved patch)."""
PLANE_SPREAD_RATIO = 0.05
"""...and its middle eigenvalue at least this fraction of the largest: the points span two
directions, not one scan line (thesis §8-2: "not all on one scan line")."""


@dataclass(frozen=True, slots=True)
class Geometry:
    """Fitted primitives for the source points in ``index``: a point on it and a unit direction
    (line direction for corners, plane normal for surfaces)."""

    index: IntArray
    centre: FloatArray
    direction: FloatArray
    source: IntArray | None = None
    """Which of several target clouds each primitive came from (None: a single cloud)."""

    def labelled(self, source: int) -> Geometry:
        """The same primitives, all from target cloud ``source``."""
        return Geometry(self.index, self.centre, self.direction, np.full(self.index.size, source))


class PlaneTarget(Protocol):
    """Anything surface points can be matched to."""

    def fit_planes(self, query: FloatArray, k: int, max_distance_m: float) -> Geometry: ...


class TargetCloud:
    """A target point set with its KD tree; ``source`` labels each point with the cloud it came
    from when several are pooled (a fitted line is labelled by its nearest point)."""

    def __init__(self, points: FloatArray, source: IntArray | None = None) -> None:
        self.points = np.ascontiguousarray(points, dtype=np.float64)
        self.source = source
        self.tree = NearestTree(self.points)

    def __len__(self) -> int:
        return len(self.points)

    def fit_lines(self, query: FloatArray, k: int, max_distance_m: float) -> Geometry:
        return fit_lines(self, query, k, max_distance_m)

    def fit_planes(self, query: FloatArray, k: int, max_distance_m: float) -> Geometry:
        return fit_planes(self, query, k, max_distance_m)


def _neighbourhoods(
    target: TargetCloud, query: FloatArray, k: int, max_distance_m: float
) -> tuple[IntArray, FloatArray, IntArray | None]:
    """Indices of queries with ``k`` neighbours all within ``max_distance_m``, those
    neighbours ``(M, k, 3)`` and the source label of each one's nearest neighbour."""
    if len(target) < k or len(query) == 0:
        return np.empty(0, dtype=np.int64), np.empty((0, k, 3)), None
    dist, idx = target.tree.query(query, k, max_distance_m)
    ok = np.isfinite(dist[:, -1])
    source = None if target.source is None else target.source[idx[ok, 0]]
    return np.flatnonzero(ok), target.points[idx[ok]], source


def _principal_axes(nbrs: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    centre = nbrs.mean(axis=1)
    d = nbrs - centre[:, None, :]
    cov = np.einsum("mki,mkj->mij", d, d) / nbrs.shape[1]
    eigval, eigvec = np.linalg.eigh(cov)  # ascending
    return centre, eigval, eigvec


def fit_lines(target: TargetCloud, query: FloatArray, k: int, max_distance_m: float) -> Geometry:
    """Line through the ``k`` nearest target corners of each query point."""
    index, nbrs, source = _neighbourhoods(target, query, k, max_distance_m)
    if index.size == 0:
        return Geometry(index, np.empty((0, 3)), np.empty((0, 3)))
    centre, eigval, eigvec = _principal_axes(nbrs)
    ok = eigval[:, 2] > LINE_EIGEN_RATIO * eigval[:, 1]
    return Geometry(index[ok], centre[ok], eigvec[ok, :, 2], None if source is None else source[ok])


def fit_planes(target: TargetCloud, query: FloatArray, k: int, max_distance_m: float) -> Geometry:
    """Plane through the ``k`` nearest target surface points of each query point."""
    index, nbrs, source = _neighbourhoods(target, query, k, max_distance_m)
    if index.size == 0:
        return Geometry(index, np.empty((0, 3)), np.empty((0, 3)))
    centre, eigval, eigvec = _principal_axes(nbrs)
    ok = (eigval[:, 0] < PLANE_EIGEN_RATIO * eigval[:, 1]) & (
        eigval[:, 1] > PLANE_SPREAD_RATIO * eigval[:, 2]
    )
    ok &= eigval[:, 0] < MAX_PLANE_THICKNESS_M**2
    return Geometry(index[ok], centre[ok], eigvec[ok, :, 0], None if source is None else source[ok])
