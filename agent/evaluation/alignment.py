"""Aligning an estimated trajectory onto the ground truth before computing absolute errors.

- :func:`align_se3`: Umeyama's least-squares rigid alignment of the positions (rotation and
  translation, no scale), as ``evo_ape --align``.
- :func:`align_origin`: the first poses made to coincide, ``P'_i = GT_0 · P_0⁻¹ · P_i`` (thesis
  eq. 11-1/11-2, evo's ``--align_origin``); then ``GT_i⁻¹ P'_i = (GT_0⁻¹GT_i)⁻¹(P_0⁻¹P_i)``, the
  thesis's absolute error (eq. 11-5).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from agent.evaluation.errors import EvaluationError
from shared import se3

FloatArray = npt.NDArray[np.float64]

MIN_SINGULAR_VALUE = float(np.finfo(np.float64).eps)
"""Cross-covariance singular values below this count as zero (degenerate geometry)."""


def umeyama_rigid(src_xyz: FloatArray, dst_xyz: FloatArray) -> FloatArray:
    """Pose ``T_dst_src`` (4×4) minimising ``Σ |dst_i − T·src_i|²`` over rotations + translations.

    Umeyama (1991), eqs. 34-43, scale fixed to 1. Points ``(N, 3)``. Raises
    :class:`EvaluationError` if the points are (nearly) collinear, as evo does.
    """
    mean_src, mean_dst = src_xyz.mean(axis=0), dst_xyz.mean(axis=0)
    cov = (dst_xyz - mean_dst).T @ (src_xyz - mean_src) / src_xyz.shape[0]
    u, d, vt = np.linalg.svd(cov)
    if np.count_nonzero(d > MIN_SINGULAR_VALUE) < 2:
        raise EvaluationError("trajectory too degenerate (collinear) for SE(3) alignment")
    s = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0.0:
        s[2, 2] = -1.0
    R = u @ s @ vt
    return se3.from_rotation_translation(R, mean_dst - R @ mean_src)


def align_se3(T_gt: FloatArray, T_est: FloatArray) -> FloatArray:
    """Estimate poses ``(N, 4, 4)`` moved rigidly onto the ground truth (positions only fitted)."""
    T_align = umeyama_rigid(T_est[:, :3, 3], T_gt[:, :3, 3])
    return se3.compose(T_align, T_est)


def align_origin(T_gt: FloatArray, T_est: FloatArray) -> FloatArray:
    """Estimate poses ``(N, 4, 4)`` moved so that the first one equals the first ground truth."""
    return se3.compose(se3.compose(T_gt[0], se3.invert(T_est[0])), T_est)
