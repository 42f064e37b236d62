"""APE and RPE per the TUM RGB-D benchmark (thesis eqs. 11-3..11-5), numbers as evo gives them.

Poses are already associated: ``T_gt[k]`` and ``T_est[k]`` are the same instant. Translation
errors are ``|trans(E)|`` (m), rotation errors the angle of ``rot(E)`` (deg), evo's
``translation_part`` and ``rotation_angle_deg``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agent.evaluation.alignment import align_origin, align_se3
from agent.evaluation.errors import EvaluationError
from shared import se3
from shared.timeutil import NS_PER_S

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

RPE_DELTA_S = 1.0
"""Default RPE interval (s)."""
DELTA_REL_TOL = 0.1
"""A pair (i, j) is kept if |(t_j − t_i) − delta| <= this × delta (evo's ``--delta_tol``)."""


@dataclass(frozen=True)
class ErrorStats:
    """Summary of one error series (unit given by the field holding it)."""

    rmse: float
    mean: float
    median: float
    max: float
    count: int

    @staticmethod
    def of(errors: FloatArray) -> ErrorStats:
        return ErrorStats(
            rmse=float(np.sqrt(np.mean(errors**2))),
            mean=float(np.mean(errors)),
            median=float(np.median(errors)),
            max=float(np.max(errors)),
            count=int(errors.size),
        )


@dataclass(frozen=True)
class PoseErrors:
    """Translation (m) and rotation (deg) statistics of a set of error poses."""

    translation_m: ErrorStats
    rotation_deg: ErrorStats

    @staticmethod
    def of(E: FloatArray) -> PoseErrors:
        return PoseErrors(
            translation_m=ErrorStats.of(np.linalg.norm(E[:, :3, 3], axis=-1)),
            rotation_deg=ErrorStats.of(np.degrees(se3.rotation_angle_rad(E))),
        )


def _check_pair(T_gt: FloatArray, T_est: FloatArray, minimum: int) -> None:
    if T_gt.shape != T_est.shape or T_gt.ndim != 3 or T_gt.shape[1:] != (4, 4):
        raise EvaluationError(f"need two (N, 4, 4) pose arrays, got {T_gt.shape}, {T_est.shape}")
    if T_gt.shape[0] < minimum:
        raise EvaluationError(f"need at least {minimum} associated poses, got {T_gt.shape[0]}")


def ape(T_gt: FloatArray, T_est: FloatArray, align: bool) -> PoseErrors:
    """Absolute pose error of ``E_i = GT_i⁻¹ · P_i``.

    ``align=True``: the estimate is first aligned by SE(3) Umeyama (``evo_ape --align``);
    ``align=False``: by its first pose (thesis 11-1, ``evo_ape --align_origin``).
    """
    _check_pair(T_gt, T_est, 3 if align else 1)
    T_aligned = align_se3(T_gt, T_est) if align else align_origin(T_gt, T_est)
    return PoseErrors.of(se3.relative(T_gt, T_aligned))


def _nearest_index(stamps_ns: IntArray, target_ns: IntArray) -> npt.NDArray[np.intp]:
    hi = np.clip(np.searchsorted(stamps_ns, target_ns), 1, stamps_ns.size - 1)
    lo = hi - 1
    return np.where(target_ns - stamps_ns[lo] <= stamps_ns[hi] - target_ns, lo, hi)


def rpe_pairs(
    stamps_ns: npt.ArrayLike,
    delta_s: float = RPE_DELTA_S,
    *,
    all_pairs: bool = False,
    rel_tol: float = DELTA_REL_TOL,
) -> npt.NDArray[np.intp]:
    """Index pairs ``(K, 2)`` with ``t_j − t_i ≈ delta_s`` (j the stamp nearest ``t_i + delta``).

    evo (1.38) has no time unit for ``--delta`` (only f/m/d/r); seconds are the TUM benchmark's
    ``--delta_unit s``. The pair shapes follow evo's frame mode:

    consecutive (default, like evo without ``--all_pairs``): the pairs chain, each starting where
    the previous ended, ``(0, j1), (j1, j2), …``; on uniformly sampled stamps this equals evo's
    ``--delta <delta·rate> --delta_unit f``. ``all_pairs``: one pair per start index (overlapping),
    as the TUM benchmark's ``evaluate_rpe.py --fixed_delta`` and evo's ``--all_pairs``. A target
    ``t_i + delta`` past the last stamp ends the search; a pair whose interval differs from delta
    by more than ``rel_tol × delta`` (a gap in the data) is dropped, and a chain restarts after it.
    """
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    delta_ns = round(delta_s * NS_PER_S)
    if delta_ns <= 0:
        raise EvaluationError(f"RPE delta must be positive, got {delta_s} s")
    if stamps.size < 2:
        return np.zeros((0, 2), dtype=np.intp)
    tol_ns = rel_tol * delta_ns
    if all_pairs:
        start = np.flatnonzero(stamps + delta_ns <= stamps[-1])
        end = _nearest_index(stamps, stamps[start] + delta_ns)
        ok = (end > start) & (np.abs(stamps[end] - stamps[start] - delta_ns) <= tol_ns)
        return np.stack([start[ok], end[ok]], axis=1).astype(np.intp)
    pairs: list[tuple[int, int]] = []
    i = 0
    while stamps[i] + delta_ns <= stamps[-1]:  # one step per pair: ~duration / delta steps
        j = int(_nearest_index(stamps, np.array([stamps[i] + delta_ns]))[0])
        if j > i and abs(int(stamps[j] - stamps[i]) - delta_ns) <= tol_ns:
            pairs.append((i, j))
        i = max(j, i + 1)
    return np.array(pairs, dtype=np.intp).reshape(-1, 2)


def rpe(
    stamps_ns: npt.ArrayLike,
    T_gt: FloatArray,
    T_est: FloatArray,
    delta_s: float = RPE_DELTA_S,
    *,
    all_pairs: bool = False,
) -> PoseErrors:
    """Relative pose error ``E = (GT_i⁻¹GT_j)⁻¹(P_i⁻¹P_j)`` over :func:`rpe_pairs` of the stamps.

    ``stamps_ns`` are the estimate's stamps of the associated poses (evo's default, pairs taken
    from the estimate). Raises :class:`EvaluationError` if no pair spans ``delta_s``.
    """
    _check_pair(T_gt, T_est, 2)
    pairs = rpe_pairs(stamps_ns, delta_s, all_pairs=all_pairs)
    if pairs.shape[0] == 0:
        raise EvaluationError(
            f"no pose pairs {delta_s:g} s apart (within {DELTA_REL_TOL:.0%}); trajectory too short?"
        )
    i, j = pairs[:, 0], pairs[:, 1]
    E = se3.relative(se3.relative(T_gt[i], T_gt[j]), se3.relative(T_est[i], T_est[j]))
    logger.debug("RPE over %d pairs, delta %.3f s", pairs.shape[0], delta_s)
    return PoseErrors.of(E)
