"""The messages of one MCAP chunk, split with ``struct`` instead of mcap's record classes.

mcap's ``breakup_chunk`` builds every record through its generic stream reader, which costs more
than the rest of loading a raw log. A chunk's records are ``opcode (u8), length (u64), body``;
a Message body is ``channel_id (u16), sequence (u32), log_time (u64), publish_time (u64), data``
(MCAP spec, "Chunk" and "Message"). Decompression and the CRC check stay mcap's.
"""

from __future__ import annotations

import struct
from collections.abc import Collection, Iterator

from mcap.records import Chunk, Message
from mcap.stream_reader import get_chunk_data_stream

OPCODE_MESSAGE = 0x05
_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")


class ChunkRecordError(ValueError):
    """A record inside a chunk runs past the chunk's end (a damaged chunk)."""


def chunk_messages(chunk: Chunk, channel_ids: Collection[int]) -> Iterator[Message]:
    """The chunk's messages on ``channel_ids``, in stored order; CRC checked when recorded."""
    stream, size = get_chunk_data_stream(chunk, validate_crc=True)
    data = stream.read(size)
    head_size, message_head_size = _RECORD_HEAD.size, _MESSAGE_HEAD.size
    pos = 0
    while pos < size:
        if pos + head_size > size:
            raise ChunkRecordError(f"chunk record header cut at byte {pos} of {size}")
        opcode, length = _RECORD_HEAD.unpack_from(data, pos)
        body = pos + head_size
        end = body + length
        if end > size:
            raise ChunkRecordError(f"chunk record of {length} bytes at byte {pos} of {size}")
        if opcode == OPCODE_MESSAGE:
            if length < message_head_size:
                raise ChunkRecordError(f"message record of {length} bytes at byte {pos}")
            channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(data, body)
            if channel_id in channel_ids:
                yield Message(
                    channel_id=channel_id,
                    sequence=sequence,
                    log_time=log_time,
                    publish_time=publish_time,
                    data=data[body + message_head_size : end],
                )
        pos = end
