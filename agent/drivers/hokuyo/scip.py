"""SCIP 2.0 codec (Hokuyo URG/UTM protocol), pure functions for the driver and the emulator.

A reply is LF-separated lines ending in an empty line: the command echo, a status line (2 chars
+ checksum), then data lines. A checksum is ``(sum of bytes & 0x3F) + 0x30``; for
``KEY:VALUE;S`` info lines it covers ``KEY:VALUE``. Data lines carry ≤ 64 payload chars plus a
checksum; multi-char values straddle line breaks, so lines are joined before decoding. Values
are 6 bits per char (char − 0x30), most significant first: ``CB`` = 1234, ``1Dh`` = 5432.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from shared.errors import TamError

CHAR_OFFSET = 0x30
BITS_PER_CHAR = 6
CHAR_MASK = 0x3F
DATA_LINE_CHARS = 64
"""Payload chars per data line, before its checksum."""
LF = b"\n"
END = b"\n\n"
STATUS_OK = "00"
STATUS_STREAMING = "99"
STATUS_UNDEFINED_COMMAND = "0E"

IntArray = npt.NDArray[np.int64]


class ScipError(TamError):
    """Malformed SCIP bytes: bad checksum, bad encoding, bad structure."""


class ChecksumError(ScipError):
    """A line's checksum char does not match its bytes."""


@dataclass(frozen=True)
class Reply:
    """One SCIP reply: the echoed command, its status code and its data lines (still checked)."""

    echo: bytes
    status: str
    lines: tuple[bytes, ...]


def checksum(data: bytes) -> int:
    """The SCIP checksum char (as an int) of ``data``."""
    return (sum(data) & CHAR_MASK) + CHAR_OFFSET


def with_checksum(data: bytes) -> bytes:
    """``data`` followed by its checksum char."""
    return data + bytes((checksum(data),))


def check_line(line: bytes) -> bytes:
    """Payload of a ``payload + checksum`` line; raises :class:`ChecksumError` if it mismatches."""
    if len(line) < 2:
        raise ChecksumError(f"line too short for a checksum: {line!r}")
    if checksum(line[:-1]) != line[-1]:
        raise ChecksumError(f"checksum mismatch in {line[:16]!r}")
    return line[:-1]


def _check_chars(codes: npt.NDArray[np.uint8]) -> None:
    if codes.size and (
        int(codes.min()) < CHAR_OFFSET or int(codes.max()) > CHAR_OFFSET + CHAR_MASK
    ):
        raise ScipError("encoded value holds a char outside 0x30..0x6F")


def decode_int(chars: bytes) -> int:
    """Decode one 2/3/4-char value (any length ≥ 1)."""
    if not chars:
        raise ScipError("empty encoded value")
    codes = np.frombuffer(chars, dtype=np.uint8)
    _check_chars(codes)
    value = 0
    for c in chars:
        value = (value << BITS_PER_CHAR) | (c - CHAR_OFFSET)
    return value


def encode_int(value: int, n_chars: int) -> bytes:
    """Encode ``value`` in ``n_chars`` chars; raises :class:`ScipError` if it does not fit."""
    if not 0 <= value < 1 << (BITS_PER_CHAR * n_chars):
        raise ScipError(f"{value} does not fit in {n_chars} SCIP chars")
    return bytes(
        ((value >> (BITS_PER_CHAR * (n_chars - 1 - i))) & CHAR_MASK) + CHAR_OFFSET
        for i in range(n_chars)
    )


def decode_array(data: bytes, n_chars: int) -> IntArray:
    """Decode a joined payload of ``n_chars``-char values into an int64 array (vectorised)."""
    if n_chars < 1:
        raise ScipError(f"bad value width {n_chars}")
    if len(data) % n_chars:
        raise ScipError(f"payload of {len(data)} chars is not a multiple of {n_chars}")
    codes = np.frombuffer(data, dtype=np.uint8)
    _check_chars(codes)
    digits = (codes.astype(np.int64) - CHAR_OFFSET).reshape(-1, n_chars)
    shifts = BITS_PER_CHAR * np.arange(n_chars - 1, -1, -1, dtype=np.int64)
    return np.bitwise_or.reduce(digits << shifts, axis=1)


def encode_array(values: npt.ArrayLike, n_chars: int) -> bytes:
    """Encode non-negative ints into a joined payload of ``n_chars``-char values (vectorised)."""
    v = np.asarray(values, dtype=np.int64).reshape(-1)
    if v.size and (int(v.min()) < 0 or int(v.max()) >= 1 << (BITS_PER_CHAR * n_chars)):
        raise ScipError(f"a value does not fit in {n_chars} SCIP chars")
    shifts = BITS_PER_CHAR * np.arange(n_chars - 1, -1, -1, dtype=np.int64)
    digits = ((v[:, None] >> shifts) & CHAR_MASK) + CHAR_OFFSET
    return digits.astype(np.uint8).tobytes()


def encode_data_block(payload: bytes) -> bytes:
    """Split a payload into checksummed data lines of ≤ 64 chars, each ending in LF."""
    return b"".join(
        with_checksum(payload[i : i + DATA_LINE_CHARS]) + LF
        for i in range(0, len(payload), DATA_LINE_CHARS)
    )


def decode_data_block(lines: Sequence[bytes]) -> bytes:
    """Check every data line's checksum and join their payloads."""
    parts = []
    for line in lines:
        if len(line) > DATA_LINE_CHARS + 1:
            raise ScipError(f"data line of {len(line)} chars exceeds {DATA_LINE_CHARS} + checksum")
        parts.append(check_line(line))
    return b"".join(parts)


def encode_status(status: str) -> bytes:
    """A status line (2 chars + checksum), without LF."""
    return with_checksum(status.encode("ascii"))


def parse_reply(message: bytes) -> Reply:
    """Parse one reply (bytes up to, not including, the closing ``\\n\\n``).

    A 1-char status (a SCIP 1.1 sensor answering ``SCIP2.0``) carries no checksum.
    """
    lines = message.split(LF)
    if len(lines) < 2:
        raise ScipError(f"reply without a status line: {message[:32]!r}")
    echo, status_line = lines[0], lines[1]
    if len(status_line) == 1:
        status = status_line
    elif len(status_line) == 3:
        status = check_line(status_line)
    else:
        raise ScipError(f"bad status line {status_line!r}")
    try:
        text = status.decode("ascii")
    except UnicodeDecodeError as e:
        raise ScipError(f"non-ASCII status {status!r}") from e
    return Reply(echo=echo, status=text, lines=tuple(lines[2:]))


def encode_info(fields: Mapping[str, str]) -> bytes:
    """``KEY:VALUE;S`` lines (checksum over ``KEY:VALUE``), each ending in LF."""
    out = []
    for key, value in fields.items():
        body = f"{key}:{value}".encode("ascii")
        out.append(body + b";" + bytes((checksum(body),)) + LF)
    return b"".join(out)


def parse_info(lines: Sequence[bytes]) -> dict[str, str]:
    """Parse ``KEY:VALUE;S`` lines of a PP/VV/II reply into a dict, checking each checksum."""
    fields: dict[str, str] = {}
    for line in lines:
        if not line:
            continue
        if len(line) < 4 or line[-2:-1] != b";":
            raise ScipError(f"bad info line {line[:32]!r}")
        body = line[:-2]
        if checksum(body) != line[-1]:
            raise ChecksumError(f"checksum mismatch in info line {body[:32]!r}")
        key, sep, value = body.partition(b":")
        if not sep:
            raise ScipError(f"info line without ':' {body[:32]!r}")
        try:
            fields[key.decode("ascii")] = value.decode("ascii")
        except UnicodeDecodeError as e:
            raise ScipError(f"non-ASCII info line {body[:32]!r}") from e
    return fields


def parse_measurement(reply: Reply, n_chars: int) -> tuple[int, IntArray]:
    """Sensor timestamp (ms, 24 bit) and values of a GD/GS/MD/MS data reply."""
    if not reply.lines:
        raise ScipError("measurement reply without a timestamp")
    stamp_ms = decode_int(check_line(reply.lines[0]))
    data = [line for line in reply.lines[1:] if line]
    return stamp_ms, decode_array(decode_data_block(data), n_chars)


def encode_measurement(stamp_ms: int, values: npt.ArrayLike, n_chars: int) -> bytes:
    """The timestamp line and data lines of a measurement reply (after the status line)."""
    stamp = with_checksum(encode_int(stamp_ms & 0xFFFFFF, 4)) + LF
    return stamp + encode_data_block(encode_array(values, n_chars))
