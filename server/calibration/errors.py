"""Errors of the server's calibration feature (root: :class:`CalibrationServerError`).

Each carries the HTTP status it maps to; routes turn them into ``{"detail": ...}``.
"""

from __future__ import annotations

from shared.errors import TamError


class CalibrationServerError(TamError):
    status_code = 500


class InvalidValue(CalibrationServerError):
    status_code = 422


class Conflict(CalibrationServerError):
    """Flying without confirmation, a stale expected value, another apply in progress."""

    status_code = 409


class AgentUnreachable(CalibrationServerError):
    """The drone is offline or does not answer."""

    status_code = 503


class AgentRefused(CalibrationServerError):
    """The agent replied an error (its message, e.g. ``invalid: ...`` or ``conflict: ...``)."""

    status_code = 502

    def __init__(self, message: str) -> None:
        super().__init__(message)
        if message.startswith("invalid: "):
            self.status_code = 422
        elif message.startswith("conflict: "):
            self.status_code = 409
        elif message.startswith("unavailable: "):
            self.status_code = 503
