"""Errors of the inspection camera package."""

from __future__ import annotations

from shared.errors import TamError


class CameraSourceError(TamError):
    """A camera source that cannot start (bad folder, bad option) or a capture that failed."""
