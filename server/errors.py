"""Errors of the ground-station server (one root: :class:`ServerError`)."""

from __future__ import annotations

from shared.errors import TamError


class ServerError(TamError):
    """Root of every error the server raises for a user (bad settings, a port in use)."""


class SettingsError(ServerError):
    """Settings that the server refuses to start with (one line, says what to set)."""


class StartupError(ServerError):
    """The server could not start (Zenoh could not listen, the HTTP port is taken)."""
