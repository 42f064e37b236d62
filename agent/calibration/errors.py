"""Errors of zero-angle calibration (root: :class:`CalibrationError`)."""

from __future__ import annotations

from shared.errors import TamError


class CalibrationError(TamError):
    """A calibration that cannot run or whose answer would not be trustworthy."""


class Unobservable(CalibrationError):
    """The data does not determine the zero angle (no wall in front, pure rotation, hovering)."""
