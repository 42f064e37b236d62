"""Splitting chunks into messages: what mcap's own reader returns, and damage is an error."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.records import Chunk

from agent.rawlog import RawLogReader, RawLogWriter
from agent.rawlog.chunk_records import ChunkRecordError, chunk_messages
from shared import conversions as conv


def test_file_order_read_equals_mcaps_reader(tmp_path: Path) -> None:
    path = tmp_path / "log.mcap"
    with RawLogWriter(path, chunk_size=4096) as writer:
        for k in range(300):
            writer.write("/motor/joint_states", conv.joint_state_msg(k * 10**7, 0.01 * k, 3.1))
            if k % 4 == 0:
                writer.write("/scan", conv.laser_scan_msg(k * 10**7, [1.0] * 1081))
    ours = [
        (r.topic, r.log_time_ns, r.data)
        for r in RawLogReader(path).raw_messages(log_time_order=False)
    ]
    with path.open("rb") as f:
        theirs = [
            (c.topic, m.log_time, m.data)
            for _, c, m in make_reader(f).iter_messages(log_time_order=False)
        ]
    assert len(ours) == 375 and sorted(ours) == sorted(theirs)


def _chunk(records: bytes) -> Chunk:
    return Chunk(
        compression="",
        data=records,
        message_start_time=0,
        message_end_time=0,
        uncompressed_crc=zlib.crc32(records),
        uncompressed_size=len(records),
    )


def test_a_record_running_past_the_chunk_end_is_an_error() -> None:
    body = struct.pack("<HIQQ", 1, 0, 5, 5) + b"payload"
    good = struct.pack("<BQ", 0x05, len(body)) + body
    assert [m.data for m in chunk_messages(_chunk(good), {1})] == [b"payload"]
    assert list(chunk_messages(_chunk(good), {2})) == []
    cut = struct.pack("<BQ", 0x05, len(body) + 50) + body
    with pytest.raises(ChunkRecordError):
        list(chunk_messages(_chunk(cut), {1}))
    with pytest.raises(ChunkRecordError):
        list(chunk_messages(_chunk(good + b"\x05\x01"), {1}))
