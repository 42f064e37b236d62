"""Errors of the raw-log package (one root: :class:`RawLogError`)."""

from __future__ import annotations


class RawLogError(Exception):
    """A raw log that cannot be written or read; the message is one line for the operator."""
