"""The installed TAM version, for logs' metadata and the agent's ``cmd/info``."""

from __future__ import annotations

import importlib.metadata

DIST_NAME = "tam-ground-station"
"""The distribution name in ``pyproject.toml``."""


def tam_version() -> str:
    """The installed distribution's version ("unknown" when running from an uninstalled tree)."""
    try:
        return importlib.metadata.version(DIST_NAME)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"
