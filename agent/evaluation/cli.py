"""File edge of ``tam eval``: read two ``.tum`` files, evaluate, return the table text."""

from __future__ import annotations

from pathlib import Path

from agent.evaluation.errors import EvaluationError
from agent.evaluation.metrics import RPE_DELTA_S
from agent.evaluation.report import evaluate_files, format_report


def _read(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise EvaluationError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise EvaluationError(f"{path}: cannot read ({exc.__class__.__name__})") from None


def run_eval(gt_path: Path, est_path: Path, delta_s: float = RPE_DELTA_S) -> str:
    """The report table for ``tam eval --gt gt_path --est est_path --delta delta_s``.

    Raises :class:`EvaluationError` (one line, naming the file and line) for a missing, empty or
    malformed file, or trajectories that do not overlap.
    """
    gt_text, est_text = _read(gt_path), _read(est_path)
    report = evaluate_files(
        gt_text, est_text, delta_s, gt_source=str(gt_path), est_source=str(est_path)
    )
    return format_report(report)
