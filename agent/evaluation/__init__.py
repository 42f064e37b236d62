"""Trajectory evaluation: APE and RPE per the TUM RGB-D benchmark, numbers as evo gives them."""

from __future__ import annotations

from agent.evaluation.alignment import align_origin, align_se3, umeyama_rigid
from agent.evaluation.association import MAX_DIFF_S, Association, associate
from agent.evaluation.cli import run_eval
from agent.evaluation.errors import EvaluationError
from agent.evaluation.metrics import (
    DELTA_REL_TOL,
    RPE_DELTA_S,
    ErrorStats,
    PoseErrors,
    ape,
    rpe,
    rpe_pairs,
)
from agent.evaluation.report import EvalReport, evaluate, evaluate_files, format_report

__all__ = [
    "DELTA_REL_TOL",
    "MAX_DIFF_S",
    "RPE_DELTA_S",
    "Association",
    "ErrorStats",
    "EvalReport",
    "EvaluationError",
    "PoseErrors",
    "align_origin",
    "align_se3",
    "ape",
    "associate",
    "evaluate",
    "evaluate_files",
    "format_report",
    "rpe",
    "rpe_pairs",
    "run_eval",
    "umeyama_rigid",
]
