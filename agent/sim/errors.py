"""The simulator's root exception."""

from __future__ import annotations

from shared.errors import TamError


class SimError(TamError):
    """Bad simulator input (unknown scenario, negative duration, ...)."""
