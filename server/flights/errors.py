"""Errors of the flight library (root: :class:`FlightError`, itself a server error)."""

from __future__ import annotations

from server.errors import ServerError


class FlightError(ServerError):
    """Root of the flight library's errors; the message is one line for the operator."""


class FlightNotFound(FlightError, LookupError):
    """An unknown flight id, or anything that is not a plain id (HTTP 404)."""


class FlightBusy(FlightError):
    """The flight is recording (or being pulled) and cannot be changed now (HTTP 409)."""


class RecordingRefused(FlightError):
    """A recording could not start (free space below the floor, no such drone)."""


class PullError(FlightError):
    """Pulling the onboard raw log failed (no answer, checksum mismatch, no such log)."""
