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
TREE_VOXEL_M = 0.1
"""The nearest-point tree holds one grid point per voxel of this size."""
PATCH_SPREAD_RATIO = 0.005
"""A patch spans two lines by construction, so only a near-degenerate spread is refused (a far
wall's patch is ~0.5 m along the lines and ~2 m across them)."""


class OrganizedCloud:
    """A corrected sweep as a ``(scans, beams, 3)`` grid in ``odom`` (NaN where no return)."""

    def __init__(self, grid_odom: FloatArray) -> None:
        self.grid = grid_odom
        scans, beams, _ = grid_odom.shape
        self.shape = (scans, beams)
        flat = grid_odom.reshape(-1, 3)
        valid = np.flatnonzero(np.all(np.isfinite(flat), axis=1))
        keep = valid[voxel_first_indices(flat[valid], TREE_VOXEL_M)]
        self._flat_index = keep
        self.tree = cKDTree(flat[keep]) if keep.size else None

    def fit_planes(self, query: FloatArray, k: int, max_distance_m: float) -> Geometry:
        """Planes for ``query`` points (``k`` is unused: the patch size is fixed)."""
        empty = Geometry(np.empty(0, dtype=np.int64), np.empty((0, 3)), np.empty((0, 3)))
        if self.tree is None or len(query) == 0:
            return empty
        dist, j = self.tree.query(query, distance_upper_bound=max_distance_m)
        found = np.flatnonzero(np.isfinite(dist))
        if found.size == 0:
            return empty
        s1, b1 = np.divmod(self._flat_index[j[found]], self.shape[1])
        ds = np.arange(-PATCH_SCANS, PATCH_SCANS + 1)
        db = np.arange(-PATCH_BEAMS, PATCH_BEAMS + 1)
        ss = np.clip(s1[:, None, None] + ds[None, :, None], 0, self.shape[0] - 1)
        bb = np.clip(b1[:, None, None] + db[None, None, :], 0, self.shape[1] - 1)
        patch = self.grid[ss, bb].reshape(found.size, -1, 3)  # (M, P, 3)
        anchor = self.grid[s1, b1]
        w = np.all(np.isfinite(patch), axis=2)
        patch = np.where(w[..., None], patch, 0.0)
        w &= np.linalg.norm(patch - anchor[:, None, :], axis=2) < PATCH_RADIUS_M
        lines_used = w.reshape(found.size, ds.size, db.size).sum(axis=2) >= 2
        spans = lines_used[:, PATCH_SCANS] & (lines_used.sum(axis=1) >= 2)
        n = w.sum(axis=1)
        ok = spans & (n >= 5)
        wf = w.astype(np.float64)
        centre = np.einsum("mp,mpi->mi", wf, patch) / np.maximum(n, 1)[:, None]
        d = (patch - centre[:, None, :]) * wf[..., None]
        cov = np.einsum("mpi,mpj->mij", d, d) / np.maximum(n, 1)[:, None, None]
        eigval, eigvec = np.linalg.eigh(cov)
        ok &= eigval[:, 0] < PLANE_EIGEN_RATIO * eigval[:, 1]
        ok &= eigval[:, 1] > PATCH_SPREAD_RATIO * eigval[:, 2]
        ok &= eigval[:, 0] < MAX_PLANE_THICKNESS_M**2
        # Anchor the plane at the nearest point, not the centroid: on a curved surface (the
        # fuselage) the centroid sits inside by a third of the sagitta and would bias residuals.
        return Geometry(found[ok], anchor[ok], eigvec[ok, :, 0])
