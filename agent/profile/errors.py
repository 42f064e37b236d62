"""Errors of the drone profile."""

from __future__ import annotations

from shared.errors import TamError


class ProfileError(TamError):
    """A drone profile that cannot be read, does not validate, or cannot be written."""
