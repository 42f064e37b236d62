"""One evaluation run: associate, APE (two alignments), RPE, and a small text table."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agent.evaluation.association import MAX_DIFF_S, associate
from agent.evaluation.errors import EvaluationError
from agent.evaluation.metrics import RPE_DELTA_S, PoseErrors, ape, rpe
from shared.timeutil import NS_PER_S
from shared.tum import TumFormatError, parse_tum


@dataclass(frozen=True)
class EvalReport:
    """All numbers of one ``tam eval`` run (translation m, rotation deg, times epoch ns)."""

    gt_poses: int
    est_poses: int
    associated: int
    start_ns: int
    end_ns: int
    delta_s: float
    max_diff_s: float
    ape_se3: PoseErrors | None
    """None when the ground-truth positions are too degenerate to fit a rotation (a hover)."""
    ape_origin: PoseErrors
    rpe: PoseErrors

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / NS_PER_S


def evaluate(
    gt_stamps_ns: npt.ArrayLike,
    T_gt: npt.NDArray[np.float64],
    est_stamps_ns: npt.ArrayLike,
    T_est: npt.NDArray[np.float64],
    delta_s: float = RPE_DELTA_S,
    max_diff_s: float = MAX_DIFF_S,
) -> EvalReport:
    """Associate the two trajectories and compute APE (SE(3)- and origin-aligned) and RPE."""
    gt_stamps = np.asarray(gt_stamps_ns, dtype=np.int64)
    est_stamps = np.asarray(est_stamps_ns, dtype=np.int64)
    match = associate(gt_stamps, est_stamps, max_diff_s)
    T_gt_m, T_est_m = T_gt[match.gt_idx], T_est[match.est_idx]
    stamps_m = est_stamps[match.est_idx]
    return EvalReport(
        gt_poses=int(gt_stamps.size),
        est_poses=int(est_stamps.size),
        associated=match.count,
        start_ns=int(stamps_m[0]),
        end_ns=int(stamps_m[-1]),
        delta_s=delta_s,
        max_diff_s=max_diff_s,
        ape_se3=_ape_se3_or_none(T_gt_m, T_est_m),
        ape_origin=ape(T_gt_m, T_est_m, align=False),
        rpe=rpe(stamps_m, T_gt_m, T_est_m, delta_s),
    )


def _ape_se3_or_none(
    T_gt: npt.NDArray[np.float64], T_est: npt.NDArray[np.float64]
) -> PoseErrors | None:
    try:
        return ape(T_gt, T_est, align=True)
    except EvaluationError:  # e.g. a hovering drone: no rotation is observable from positions
        return None


def evaluate_files(
    gt_text: str,
    est_text: str,
    delta_s: float = RPE_DELTA_S,
    *,
    gt_source: str = "ground truth",
    est_source: str = "estimate",
    max_diff_s: float = MAX_DIFF_S,
) -> EvalReport:
    """:func:`evaluate` on the texts of two ``.tum`` files; errors name the source."""
    try:
        gt_stamps, T_gt = parse_tum(gt_text, source=gt_source)
        est_stamps, T_est = parse_tum(est_text, source=est_source)
    except TumFormatError as exc:
        raise EvaluationError(str(exc)) from exc
    for source, stamps in ((gt_source, gt_stamps), (est_source, est_stamps)):
        if stamps.size == 0:
            raise EvaluationError(f"{source}: no poses (empty TUM file)")
    return evaluate(gt_stamps, T_gt, est_stamps, T_est, delta_s, max_diff_s)


def format_report(report: EvalReport) -> str:
    """A small fixed-width table of the report."""
    header = (
        f"{'':<24}{'pairs':>7}{'RMSE m':>10}{'mean m':>10}{'median m':>10}{'max m':>10}"
        f"{'RMSE deg':>10}"
    )
    rows = [
        ("APE (SE(3)-aligned)", report.ape_se3),
        ("APE (origin-aligned)", report.ape_origin),
        (f"RPE ({report.delta_s:g} s)", report.rpe),
    ]
    lines = [
        f"associated poses: {report.associated} (ground truth {report.gt_poses}, estimate "
        f"{report.est_poses}, max diff {report.max_diff_s:g} s) over {report.duration_s:.3f} s "
        f"from {report.start_ns / NS_PER_S:.3f} s",
        header,
    ]
    for name, err in rows:
        if err is None:
            lines.append(f"{name:<24}{'n/a: positions too degenerate (e.g. a hover) to align':>57}")
            continue
        t = err.translation_m
        lines.append(
            f"{name:<24}{t.count:>7}{t.rmse:>10.4f}{t.mean:>10.4f}{t.median:>10.4f}{t.max:>10.4f}"
            f"{err.rotation_deg.rmse:>10.4f}"
        )
    return "\n".join(lines)
