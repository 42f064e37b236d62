"""Nearest-timestamp association of two trajectories (as ``evo.core.sync``, nearest_time)."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agent.evaluation.errors import EvaluationError
from shared.timeutil import NS_PER_S

logger = logging.getLogger(__name__)

MAX_DIFF_S = 0.01
"""Default largest |t_gt − t_est| (s) for two poses to be associated (evo's default)."""


@dataclass(frozen=True)
class Association:
    """Index pairs: ``gt_idx[k]`` and ``est_idx[k]`` are the same instant, k in time order."""

    gt_idx: npt.NDArray[np.intp]
    est_idx: npt.NDArray[np.intp]

    @property
    def count(self) -> int:
        return int(self.gt_idx.size)


def _nearest_within(
    short_ns: npt.NDArray[np.int64], long_ns: npt.NDArray[np.int64], max_diff_ns: int
) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    hi = np.clip(np.searchsorted(long_ns, short_ns, side="right"), 0, long_ns.size - 1)
    lo = np.maximum(hi - 1, 0)
    diff_hi = long_ns[hi] - short_ns  # may be negative past the end: then lo == hi wins
    diff_lo = np.where(hi > 0, short_ns - long_ns[lo], np.iinfo(np.int64).max)
    use_hi = (np.abs(diff_hi) <= max_diff_ns) & (np.abs(diff_hi) < np.abs(diff_lo))
    use_lo = ~use_hi & (np.abs(diff_lo) <= max_diff_ns)
    best = np.where(use_hi, hi, lo)
    keep = use_hi | use_lo
    return np.flatnonzero(keep), best[keep]


def associate(
    gt_stamps_ns: npt.ArrayLike, est_stamps_ns: npt.ArrayLike, max_diff_s: float = MAX_DIFF_S
) -> Association:
    """Pair each pose of the trajectory with fewer poses to its nearest stamp in the other one.

    Like ``evo.core.sync.associate_trajectories``: the shorter trajectory (the estimate on a tie)
    keeps every pose that has a partner within ``max_diff_s``; a pose of the longer one may serve
    twice; ties go to the earlier stamp. Stamps are sorted int epoch ns. Raises
    :class:`EvaluationError` if nothing matches.
    """
    gt = np.asarray(gt_stamps_ns, dtype=np.int64)
    est = np.asarray(est_stamps_ns, dtype=np.int64)
    if gt.size == 0 or est.size == 0:
        raise EvaluationError("cannot associate an empty trajectory")
    max_diff_ns = round(max_diff_s * NS_PER_S)
    if est.size > gt.size:
        gt_idx, est_idx = _nearest_within(gt, est, max_diff_ns)
    else:
        est_idx, gt_idx = _nearest_within(est, gt, max_diff_ns)
    if gt_idx.size == 0:
        raise EvaluationError(
            f"no matching timestamps between ground truth and estimate within {max_diff_s} s "
            f"(ground truth {gt[0] / NS_PER_S:.3f}..{gt[-1] / NS_PER_S:.3f} s, estimate "
            f"{est[0] / NS_PER_S:.3f}..{est[-1] / NS_PER_S:.3f} s)"
        )
    logger.info(
        "associated %d poses (ground truth %d, estimate %d)", gt_idx.size, gt.size, est.size
    )
    return Association(gt_idx=gt_idx, est_idx=est_idx)
