"""Serving a (possibly growing) file: HTTP ``Range`` parsing and a bounded byte stream.

Only single ``bytes=`` ranges are supported (``a-b``, ``a-``, ``-n``); a body is never longer
than the length it was computed for, even while the file grows behind it.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

from server.flights.errors import FlightError

READ_BLOCK_BYTES = 1 << 20
_RANGE_RE = re.compile(r"^bytes=(\d*)-(\d*)$")


class RangeNotSatisfiable(FlightError):
    """A ``Range`` header that does not fit the file (HTTP 416)."""


def parse_range(header: str, length: int) -> tuple[int, int]:
    """``(first, last)`` byte positions (inclusive) of ``header`` in a body of ``length`` bytes;
    raises :class:`RangeNotSatisfiable`."""
    match = _RANGE_RE.match(header.strip())
    if match is None:
        raise RangeNotSatisfiable(f"unsupported range {header[:80]!r}: use bytes=first-last")
    first_text, last_text = match.groups()
    if not first_text:
        if not last_text or int(last_text) == 0:
            raise RangeNotSatisfiable(f"empty suffix range {header[:80]!r}")
        first, last = max(0, length - int(last_text)), length - 1
    else:
        first = int(first_text)
        last = min(int(last_text), length - 1) if last_text else length - 1
        if last_text and int(last_text) < first:
            raise RangeNotSatisfiable(f"range {header[:80]!r} ends before it starts")
    if first >= length or length == 0:
        raise RangeNotSatisfiable(f"range {header[:80]!r} starts past the end ({length} bytes)")
    return first, last


def iter_file(path: Path, first: int, length: int) -> Iterator[bytes]:
    """Exactly ``length`` bytes of ``path`` from ``first`` (fewer only if the file shrank)."""
    with path.open("rb") as stream:
        stream.seek(first)
        left = length
        while left > 0:
            block = stream.read(min(READ_BLOCK_BYTES, left))
            if not block:
                return
            left -= len(block)
            yield block
