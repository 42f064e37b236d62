"""Plane correspondences against an organized sweep (thesis §6-2 "Ordered Cloud", §8-2).

A rotating 2D laser samples a far wall densely *along* each scan line but sparsely *across* them
(40 lines per half turn: 1.6 m apart at 20 m), so the k nearest points of a query usually lie on a
single line and span no plane. Keeping the corrected sweep as its ``(scans, beams)`` grid fixes
this the thesis's way: take the nearest target point, then a patch of its neighbours on the same
and the adjacent scan lines, and fit the plane to that patch.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from agent.odometry.correspondences import (
    MAX_PLANE_THICKNESS_M,
    PLANE_EIGEN_RATIO,
    Geometry,
)
from agent.odometry.voxel import voxel_first_indices

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

PATCH_SCANS = 1
"""Adjacent scan lines either side in a patch."""
PATCH_BEAMS = 3
"""Neighbouring beams either side on each line."""
PATCH_RADIUS_M = 3.0
"""Patch points farther than this from the nearest point are not used."""
TREE_VOXEL_M = 0.2
"""The nearest-point tree holds one grid point per voxel of this size."""
PATCH_SPREAD_RATIO = 0.005
"""A patch spans two lines by construction, so only a near-degenerate spread is refused (a far
wall's patch is ~0.5 m along the lines and ~2 m across them)."""


class OrganizedCloud:
    """A corrected sweep as a ``(scans, beams, 3)`` grid in ``odom`` (NaN where no return).

    A cell's plane is fitted the first time a query lands on it and kept, so later rounds, and
    later sweeps matching this one as a keyframe, only look it up.
    """

    def __init__(self, grid_odom: FloatArray) -> None:
        self.grid = grid_odom
        flat = grid_odom.reshape(-1, 3)
        valid = np.flatnonzero(np.all(np.isfinite(flat), axis=1))
        self.cells = valid[voxel_first_indices(flat[valid], TREE_VOXEL_M)]
        self.points = flat[self.cells]
        self.tree = cKDTree(self.points) if self.points.size else None
        # Planes are fitted lazily, once per cell, for the cells matching actually asks about.
        self._fitted = np.zeros(self.cells.size, dtype=bool)
        self._ok = np.zeros(self.cells.size, dtype=bool)
        self._normals = np.zeros((self.cells.size, 3))

    def __len__(self) -> int:
        return len(self.points)

    def fit_planes(self, query: FloatArray, k: int, max_distance_m: float) -> Geometry:
        """Planes for ``query`` points (``k`` is unused: the patch size is fixed).

        The plane is anchored at the nearest cell, not at its patch's centroid: on a curved
        surface (the fuselage) the centroid sits inside by a third of the sagitta and would bias
        residuals.
        """
        if self.tree is None or len(query) == 0:
            return Geometry(np.empty(0, dtype=np.int64), np.empty((0, 3)), np.empty((0, 3)))
        dist, j = self.tree.query(query, distance_upper_bound=max_distance_m)
        found = np.flatnonzero(np.isfinite(dist))
        j = j[found]
        new = np.unique(j[~self._fitted[j]])
        if new.size:
            self._ok[new], self._normals[new] = _patch_planes(self.grid, self.cells[new])
            self._fitted[new] = True
        good = self._ok[j]
        return Geometry(found[good], self.points[j[good]], self._normals[j[good]])


def _patch_planes(grid: FloatArray, cells: IntArray) -> tuple[npt.NDArray[np.bool_], FloatArray]:
    """Plane normal of the patch around each of ``cells`` and whether it is a good plane."""
    scans, beams, _ = grid.shape
    s1, b1 = np.divmod(cells, beams)
    ds = np.arange(-PATCH_SCANS, PATCH_SCANS + 1)
    db = np.arange(-PATCH_BEAMS, PATCH_BEAMS + 1)
    ss = np.clip(s1[:, None, None] + ds[None, :, None], 0, scans - 1)
    bb = np.clip(b1[:, None, None] + db[None, None, :], 0, beams - 1)
    patch = grid[ss, bb].reshape(cells.size, -1, 3)  # (M, P, 3)
    anchor = grid[s1, b1]
    w = np.all(np.isfinite(patch), axis=2)
    patch = np.where(w[..., None], patch, 0.0)
    w &= np.linalg.norm(patch - anchor[:, None, :], axis=2) < PATCH_RADIUS_M
    lines_used = w.reshape(cells.size, ds.size, db.size).sum(axis=2) >= 2
    spans = lines_used[:, PATCH_SCANS] & (lines_used.sum(axis=1) >= 2)
    n = w.sum(axis=1)
    inv_n = 1.0 / np.maximum(n, 1)
    centre = patch.sum(axis=1) * inv_n[:, None]  # invalid entries are zeros
    d = np.where(w[..., None], patch - centre[:, None, :], 0.0)
    cov = np.empty((cells.size, 3, 3))
    for i in range(3):  # six products, not an einsum: several times faster on small axes
        for j in range(i, 3):
            cov[:, i, j] = cov[:, j, i] = (d[..., i] * d[..., j]).sum(axis=1) * inv_n
    eigval, eigvec = np.linalg.eigh(cov)
    ok = spans & (n >= 5)
    ok &= eigval[:, 0] < PLANE_EIGEN_RATIO * eigval[:, 1]
    ok &= eigval[:, 1] > PATCH_SPREAD_RATIO * eigval[:, 2]
    ok &= eigval[:, 0] < MAX_PLANE_THICKNESS_M**2
    return ok, eigvec[:, :, 0]
