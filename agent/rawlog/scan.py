"""Linear scan of an MCAP file, used when its summary is missing (a truncated or killed log).

The scan reads records from the start until the end or the first damaged record, and remembers
schemas, channels, metadata, and where each intact chunk starts, so messages up to the damage
can be read back in log-time order.
"""

from __future__ import annotations

import heapq
import logging
import struct
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import IO

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

logger = logging.getLogger(__name__)

#: What the mcap library raises on damaged bytes (short reads, bad CRCs, bad compression).
DAMAGE_ERRORS: tuple[type[BaseException], ...] = (
    McapError,
    EOFError,
    OSError,
    ValueError,
    KeyError,
    IndexError,
    RuntimeError,  # lz4
    MemoryError,
    struct.error,
    zstandard.ZstdError,
)
_RECORD_PREFIX_BYTES = 1 + 8  # opcode, length
RECORD_SIZE_LIMIT_BYTES = 1 << 30


@dataclass(slots=True)
class ChunkRef:
    """An intact chunk: where its record starts and its earliest message log time."""

    offset: int
    start_ns: int


@dataclass(slots=True)
class ScanResult:
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    chunks: list[ChunkRef] = field(default_factory=list)
    loose: list[Message] = field(default_factory=list)  # messages outside chunks
    counts: dict[int, int] = field(default_factory=dict)  # channel id -> messages
    start_ns: int | None = None
    end_ns: int | None = None
    damage: str | None = None  # one line; None if the scan reached the footer

    def _count(self, message: Message) -> None:
        self.counts[message.channel_id] = self.counts.get(message.channel_id, 0) + 1
        t = message.log_time
        self.start_ns = t if self.start_ns is None else min(self.start_ns, t)
        self.end_ns = t if self.end_ns is None else max(self.end_ns, t)


def scan(stream: IO[bytes]) -> ScanResult:
    """Read records until the footer or the first damaged record."""
    result = ScanResult()
    records = StreamReader(
        stream, emit_chunks=True, validate_crcs=True, record_size_limit=RECORD_SIZE_LIMIT_BYTES
    ).records
    reached_footer = False
    while True:
        offset = stream.tell()
        try:
            record = next(records)
            if isinstance(record, Chunk):
                inner = breakup_chunk(record, validate_crc=True)
        except StopIteration:
            reached_footer = True
            break
        except DAMAGE_ERRORS as exc:
            result.damage = describe_damage(exc, offset)
            break
        if isinstance(record, Header):
            result.header = record
        elif isinstance(record, Schema):
            result.schemas[record.id] = record
        elif isinstance(record, Channel):
            result.channels[record.id] = record
        elif isinstance(record, Metadata):
            result.metadata.append(record)
        elif isinstance(record, Message):
            result.loose.append(record)
            result._count(record)
        elif isinstance(record, Chunk):
            _scan_chunk(result, offset, inner)
    if not reached_footer and result.damage is None:
        result.damage = "ends without a footer"
    return result


def describe_damage(exc: BaseException, offset: int) -> str:
    """One line for a damaged record starting at ``offset``."""
    if isinstance(exc, struct.error | EndOfFile | EOFError):
        return f"cut in the middle of the record at byte {offset}"
    return f"damaged record at byte {offset} ({type(exc).__name__}: {exc})"


def _scan_chunk(result: ScanResult, offset: int, inner: Sequence[object]) -> None:
    start_ns = None
    for record in inner:
        if isinstance(record, Schema):
            result.schemas[record.id] = record
        elif isinstance(record, Channel):
            result.channels[record.id] = record
        elif isinstance(record, Message):
            result._count(record)
            start_ns = record.log_time if start_ns is None else min(start_ns, record.log_time)
    if start_ns is not None:
        result.chunks.append(ChunkRef(offset, start_ns))


def read_chunk_messages(stream: IO[bytes], ref: ChunkRef) -> list[Message]:
    stream.seek(ref.offset + _RECORD_PREFIX_BYTES)
    chunk = Chunk.read(ReadDataStream(stream))
    return [r for r in breakup_chunk(chunk, validate_crc=True) if isinstance(r, Message)]


def iter_in_log_time_order(stream: IO[bytes], result: ScanResult) -> Iterator[Message]:
    """Messages of the intact chunks (and loose messages) merged into log-time order.

    Chunks are read one at a time in file order; a buffered message is released once no later
    chunk can hold an earlier one (its time is below every later chunk's start time).
    """
    units: list[list[Message] | ChunkRef] = [[m] for m in result.loose]
    units += result.chunks  # loose messages are held in memory; order among units is by start
    starts = [u.start_ns if isinstance(u, ChunkRef) else u[0].log_time for u in units]
    order = sorted(range(len(units)), key=lambda i: starts[i])
    heap: list[tuple[int, int, int, Message]] = []
    for rank, i in enumerate(order):
        unit = units[i]
        batch = read_chunk_messages(stream, unit) if isinstance(unit, ChunkRef) else unit
        for j, message in enumerate(batch):
            heapq.heappush(heap, (message.log_time, rank, j, message))
        next_start = starts[order[rank + 1]] if rank + 1 < len(order) else None
        while heap and (next_start is None or heap[0][0] < next_start):
            yield heapq.heappop(heap)[3]
