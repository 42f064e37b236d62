"""Onboard raw logs over Zenoh commands, for the ground station to pull after landing.

``cmd/logs`` (no payload) → JSON ``{"logs": [{"name", "size", "sha256", "active"}]}``: every
``*.mcap`` in the record folder, oldest first. The log being recorded (``active``) grows, so
``size`` and ``sha256`` describe its first ``size`` bytes, which never change (append-only).
``cmd/logs/chunk`` (JSON ``{"name", "offset", "length"}``, length ≤ 1 MiB) → those raw bytes
(fewer at the end of the file). Names are plain file names inside the folder; anything else,
symlinks included, is refused with a :class:`CommandError`.

Wire it: ``for command, handler in LogTransfer(record_dir, active).handlers().items():
publisher.add_command(command, handler)``.
"""

from __future__ import annotations

import hashlib
import json
import re
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agent.live.commands import CommandError, CommandHandler

LIST_COMMAND = "logs"
CHUNK_COMMAND = "logs/chunk"
MAX_CHUNK_BYTES = 1 << 20
HASH_BLOCK_BYTES = 1 << 20
_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,150}\.mcap$")


class LogTransfer:
    """Serves the ``.mcap`` logs of ``record_dir``; ``active()`` is the one being written."""

    def __init__(self, record_dir: Path, active: Callable[[], Path | None] = lambda: None) -> None:
        self._dir = record_dir.expanduser()
        self._active = active
        self._hashes: dict[tuple[str, int, int], str] = {}  # (name, size, mtime) -> sha256
        self._lock = threading.Lock()

    def handlers(self) -> dict[str, CommandHandler]:
        """Command name → handler, for ``ZenohPublisher.add_command``."""
        return {LIST_COMMAND: self.list_logs, CHUNK_COMMAND: self.read_chunk}

    def list_logs(self, payload: bytes | None) -> bytes:
        """The ``cmd/logs`` handler (see the module docstring)."""
        del payload
        active = self._active()
        active_name = active.name if active is not None else None
        logs = []
        if self._dir.is_dir():
            for path in sorted(self._dir.iterdir()):
                if not _NAME_RE.match(path.name) or path.is_symlink() or not path.is_file():
                    continue
                st = path.stat()
                logs.append(
                    {
                        "name": path.name,
                        "size": st.st_size,
                        "sha256": self._sha256(path, st.st_size, st.st_mtime_ns),
                        "active": path.name == active_name,
                    }
                )
        return json.dumps({"logs": logs}).encode("utf-8")

    def read_chunk(self, payload: bytes | None) -> bytes:
        """The ``cmd/logs/chunk`` handler (see the module docstring)."""
        request = _parse_request(payload)
        path = self._path(request["name"])
        offset, length = request["offset"], request["length"]
        size = path.stat().st_size
        if offset > size:
            raise CommandError(f"offset {offset} is past the end of {path.name} ({size} bytes)")
        with path.open("rb") as stream:
            stream.seek(offset)
            return stream.read(length)

    def _path(self, name: str) -> Path:
        if not _NAME_RE.match(name):
            raise CommandError(f"not a log name: {name[:80]!r}")
        path = self._dir / name
        if path.is_symlink() or not path.is_file() or path.resolve().parent != self._dir.resolve():
            raise CommandError(f"no such log: {name}")
        return path

    def _sha256(self, path: Path, size: int, mtime_ns: int) -> str:
        key = (path.name, size, mtime_ns)
        with self._lock:
            known = self._hashes.get(key)
        if known is not None:
            return known
        digest = hashlib.sha256()
        with path.open("rb") as stream:
            left = size
            while left > 0:
                block = stream.read(min(HASH_BLOCK_BYTES, left))
                if not block:
                    break
                digest.update(block)
                left -= len(block)
        value = digest.hexdigest()
        with self._lock:
            self._hashes[key] = value
        return value


def _parse_request(payload: bytes | None) -> dict[str, Any]:
    if not payload:
        raise CommandError('expected JSON {"name", "offset", "length"}')
    try:
        request = json.loads(payload)
    except ValueError:
        raise CommandError("the chunk request is not JSON") from None
    if not isinstance(request, dict):
        raise CommandError('expected JSON {"name", "offset", "length"}')
    name, offset, length = request.get("name"), request.get("offset"), request.get("length")
    if not isinstance(name, str):
        raise CommandError("name must be a string")
    for field, value in (("offset", offset), ("length", length)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise CommandError(f"{field} must be a non-negative integer")
    assert isinstance(length, int)
    if length > MAX_CHUNK_BYTES:
        raise CommandError(f"length {length} is over the {MAX_CHUNK_BYTES}-byte chunk limit")
    return {"name": name, "offset": offset, "length": length}
