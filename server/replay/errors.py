"""Errors of flight replay (root: :class:`ReplayError`, a :class:`server.errors.ServerError`)."""

from __future__ import annotations

from server.errors import ServerError


class ReplayError(ServerError):
    """A flight that cannot be replayed (unreadable, no index, no poses) or a bad request."""


class SessionNotFound(ReplayError, LookupError):
    """No replay session of that id (closed, timed out, or never opened)."""
