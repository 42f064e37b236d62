"""Root exception of the project. Every error meant for a user derives from :class:`TamError`.

The CLI turns a ``TamError`` into a one-line message and a non-zero exit; anything else is a bug.
"""

from __future__ import annotations


class TamError(Exception):
    """An error caused by input or environment (bad file, bad argument), not by a bug."""
