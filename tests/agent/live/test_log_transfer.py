"""The onboard-log commands: list with checksums, chunks, and names that must not escape."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pytest

from agent.live.commands import CommandError
from agent.live.log_transfer import MAX_CHUNK_BYTES, LogTransfer

LOG_NAME = "d1-20261212T120000.000Z.mcap"


def _logs(transfer: LogTransfer) -> dict[str, dict]:
    return {e["name"]: e for e in json.loads(transfer.list_logs(None))["logs"]}


def _chunk(transfer: LogTransfer, name: str, offset: int, length: int) -> bytes:
    return transfer.read_chunk(
        json.dumps({"name": name, "offset": offset, "length": length}).encode()
    )


@pytest.fixture
def record_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "agent"
    folder.mkdir()
    (folder / LOG_NAME).write_bytes(os.urandom(3 * MAX_CHUNK_BYTES // 2))
    (folder / "notes.txt").write_text("not a log")
    return folder


def test_lists_every_log_with_size_and_sha256(record_dir: Path) -> None:
    data = (record_dir / LOG_NAME).read_bytes()
    logs = _logs(LogTransfer(record_dir))
    assert set(logs) == {LOG_NAME}
    assert logs[LOG_NAME]["size"] == len(data)
    assert logs[LOG_NAME]["sha256"] == hashlib.sha256(data).hexdigest()
    assert logs[LOG_NAME]["active"] is False


def test_chunks_reassemble_the_file(record_dir: Path) -> None:
    transfer = LogTransfer(record_dir)
    data = (record_dir / LOG_NAME).read_bytes()
    first = _chunk(transfer, LOG_NAME, 0, MAX_CHUNK_BYTES)
    rest = _chunk(transfer, LOG_NAME, len(first), MAX_CHUNK_BYTES)
    assert first + rest == data
    assert _chunk(transfer, LOG_NAME, len(data), MAX_CHUNK_BYTES) == b""


def test_the_active_log_checksum_covers_the_listed_prefix(record_dir: Path) -> None:
    active = record_dir / LOG_NAME
    transfer = LogTransfer(record_dir, lambda: active)
    listed = _logs(transfer)[LOG_NAME]
    with active.open("ab") as stream:
        stream.write(b"more bytes written after the listing")
    prefix = active.read_bytes()[: listed["size"]]
    assert listed["active"] is True
    assert hashlib.sha256(prefix).hexdigest() == listed["sha256"]


@pytest.mark.parametrize(
    "request_json",
    [
        {"name": "../secret.mcap", "offset": 0, "length": 10},
        {"name": "/etc/passwd", "offset": 0, "length": 10},
        {"name": "notes.txt", "offset": 0, "length": 10},
        {"name": "missing.mcap", "offset": 0, "length": 10},
        {"name": "link.mcap", "offset": 0, "length": 10},
        {"name": LOG_NAME, "offset": 0, "length": MAX_CHUNK_BYTES + 1},
        {"name": LOG_NAME, "offset": -1, "length": 10},
        {"name": LOG_NAME, "offset": 10**12, "length": 10},
        {"name": LOG_NAME, "offset": "0", "length": 10},
        {"name": 5, "offset": 0, "length": 10},
    ],
)
def test_bad_chunk_requests_are_refused(record_dir: Path, request_json: dict) -> None:
    secret = record_dir.parent / "secret.mcap"
    secret.write_bytes(b"secret")
    os.symlink(secret, record_dir / "link.mcap")
    transfer = LogTransfer(record_dir)
    with pytest.raises(CommandError):
        transfer.read_chunk(json.dumps(request_json).encode())
    assert "link.mcap" not in _logs(transfer)


@pytest.mark.parametrize("payload", [None, b"", b"not json", b"[1, 2]"])
def test_malformed_chunk_payloads_are_refused(record_dir: Path, payload: bytes | None) -> None:
    with pytest.raises(CommandError):
        LogTransfer(record_dir).read_chunk(payload)


def test_a_missing_record_folder_lists_nothing(tmp_path: Path) -> None:
    assert _logs(LogTransfer(tmp_path / "nowhere")) == {}
