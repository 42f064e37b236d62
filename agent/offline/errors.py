"""Errors of offline processing (root: :class:`OfflineError`)."""

from __future__ import annotations

from shared.errors import TamError


class OfflineError(TamError):
    """An offline job that cannot run: unwritable output, a log without what it needs."""
