"""Errors of the raw-log package (one root: :class:`RawLogError`)."""

from __future__ import annotations

from shared.errors import TamError


class RawLogError(TamError):
    """A raw log that cannot be written or read; the message is one line for the operator."""
