"""The live agent's root exception."""

from __future__ import annotations

from shared.errors import TamError


class LiveError(TamError):
    """A live-agent setup error (bad drone id, unusable source); never raised mid-flight."""
