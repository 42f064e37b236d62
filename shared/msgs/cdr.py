"""CDR (XCDR1, little-endian) encoding as ROS 2 and MCAP ``ros2msg``/``cdr`` channels use it.

Layout: a 4-byte encapsulation header ``00 01 00 00`` (CDR_LE), then the fields in definition
order. Every primitive is aligned to its own size (8 at most) counted from the end of the header;
strings are a uint32 length (including the NUL) followed by the bytes and a NUL; sequences are a
uint32 count followed by the elements; fixed arrays have no count. Elements of an empty sequence
are not aligned (as ``mcap_ros2`` and Fast-CDR write them).

The codec is generic: each type's parsed definition is compiled once into a list of small
per-field functions. Runs of same-sized scalars are packed with one ``struct`` call and numeric
arrays go through numpy (``frombuffer``/``tobytes``), so a 1081-beam scan costs microseconds.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from functools import cache
from operator import attrgetter
from typing import Any

import numpy as np

from shared.msgs.errors import MessageDecodeError, MessageEncodeError
from shared.msgs.spec import BYTE_TYPES, PRIMITIVE_FORMATS, REGISTRY, FieldSpec, spec_of

CDR_LE_HEADER = b"\x00\x01\x00\x00"
CDR_BE_KIND = b"\x00\x00"
#: Fast-CDR may pad a payload to a multiple of 4 bytes; more trailing bytes are an error.
MAX_TRAILING_PADDING_BYTES = 3
_ZEROS = bytes(8)
_U32 = struct.Struct("<I")

Buffer = bytes | bytearray | memoryview
Encoder = Callable[[Any, bytearray], None]
# A reader takes (payload without header, position) and returns (value, new position).
Reader = Callable[[memoryview, int], tuple[Any, int]]


def _pad(buf: bytearray, align: int) -> None:
    pad = (4 - len(buf)) % align  # position relative to the end of the 4-byte header
    if pad:
        buf += _ZEROS[:pad]


def _truncated(what: str, pos: int, need: int, left: int) -> MessageDecodeError:
    return MessageDecodeError(
        f"truncated at byte {pos + 4} reading {what} (need {need} bytes, {left} left)"
    )


# ---------------------------------------------------------------- encoders


def _scalar_group_encoder(fields: list[FieldSpec]) -> Encoder:
    packer = struct.Struct("<" + "".join(PRIMITIVE_FORMATS[f.base] for f in fields))
    align = struct.calcsize(PRIMITIVE_FORMATS[fields[0].base])
    names = [f.name for f in fields]
    getter = attrgetter(*names)
    pack = packer.pack

    if len(names) == 1:

        def encode_one(msg: Any, buf: bytearray) -> None:
            _pad(buf, align)
            buf += pack(getter(msg))

        return encode_one

    def encode_group(msg: Any, buf: bytearray) -> None:
        _pad(buf, align)
        buf += pack(*getter(msg))

    return encode_group


def _write_string(value: str, buf: bytearray) -> None:
    raw = value.encode()
    _pad(buf, 4)
    buf += _U32.pack(len(raw) + 1)
    buf += raw
    buf += b"\x00"


def _value_writer(field: FieldSpec) -> Callable[[Any, bytearray], None]:
    """Writes one element of ``field``'s base type (string or nested message)."""
    if field.is_string:
        return _write_string
    encoders = message_encoders(field.base)

    def write_message(value: Any, buf: bytearray) -> None:
        for encode in encoders:
            encode(value, buf)

    return write_message


def _numeric_array_encoder(field: FieldSpec) -> Encoder:
    dtype = np.dtype("<" + PRIMITIVE_FORMATS[field.base])
    name, size = field.name, field.size

    def encode_array(msg: Any, buf: bytearray) -> None:
        values = np.asarray(getattr(msg, name), dtype=dtype).reshape(-1)
        if size is None:
            _pad(buf, 4)
            buf += _U32.pack(values.size)
        elif values.size != size:
            raise MessageEncodeError(f"field {name!r} needs {size} values, got {values.size}")
        if values.size:
            _pad(buf, dtype.itemsize)
            buf += values.tobytes()

    return encode_array


def _bytes_encoder(field: FieldSpec) -> Encoder:
    name = field.name

    def encode_bytes(msg: Any, buf: bytearray) -> None:
        value = getattr(msg, name)
        if not isinstance(value, bytes | bytearray):
            value = np.asarray(value, dtype=np.uint8).tobytes()
        _pad(buf, 4)
        buf += _U32.pack(len(value))
        buf += value

    return encode_bytes


def _field_encoder(field: FieldSpec) -> Encoder:
    name, size = field.name, field.size
    if field.is_primitive:
        if field.base in BYTE_TYPES and size is None:
            return _bytes_encoder(field)
        return _numeric_array_encoder(field)
    write = _value_writer(field)
    if not field.is_array:

        def encode_value(msg: Any, buf: bytearray) -> None:
            write(getattr(msg, name), buf)

        return encode_value

    def encode_list(msg: Any, buf: bytearray) -> None:
        items = getattr(msg, name)
        if size is None:
            _pad(buf, 4)
            buf += _U32.pack(len(items))
        elif len(items) != size:
            raise MessageEncodeError(f"field {name!r} needs {size} items, got {len(items)}")
        for item in items:
            write(item, buf)

    return encode_list


def _is_scalar(field: FieldSpec) -> bool:
    return field.is_primitive and not field.is_array


def _scalar_size(field: FieldSpec) -> int:
    return struct.calcsize(PRIMITIVE_FORMATS[field.base])


def _groups(fields: tuple[FieldSpec, ...]) -> list[list[FieldSpec]]:
    """Split fields into runs of same-sized scalars (packed together) and single other fields."""
    groups: list[list[FieldSpec]] = []
    for field in fields:
        previous = groups[-1] if groups else None
        if (
            previous is not None
            and _is_scalar(field)
            and _is_scalar(previous[0])
            and _scalar_size(previous[0]) == _scalar_size(field)
        ):
            previous.append(field)
        else:
            groups.append([field])
    return groups


@cache
def message_encoders(full_name: str) -> tuple[Encoder, ...]:
    """The compiled per-field encoders of a registered type."""
    groups = _groups(REGISTRY[full_name].fields)
    return tuple(
        _scalar_group_encoder(g) if _is_scalar(g[0]) else _field_encoder(g[0]) for g in groups
    )


def encode(msg: object) -> bytes:
    """Encode a message as CDR with the ``00 01 00 00`` encapsulation header."""
    spec = spec_of(msg)
    buf = bytearray(CDR_LE_HEADER)
    try:
        for encoder in message_encoders(spec.full_name):
            encoder(msg, buf)
    except MessageEncodeError as exc:
        raise MessageEncodeError(f"{spec.full_name}: {exc}") from None
    except (struct.error, TypeError, ValueError, AttributeError, OverflowError) as exc:
        raise MessageEncodeError(f"{spec.full_name}: cannot encode ({exc})") from exc
    return bytes(buf)


# ---------------------------------------------------------------- decoders


def _read_count(body: memoryview, pos: int, what: str) -> tuple[int, int]:
    pos += (-pos) % 4
    if pos + 4 > len(body):
        raise _truncated(f"the length of {what}", pos, 4, len(body) - pos)
    return _U32.unpack_from(body, pos)[0], pos + 4


def _read_string(body: memoryview, pos: int) -> tuple[str, int]:
    length, pos = _read_count(body, pos, "a string")
    if length > len(body) - pos:
        raise MessageDecodeError(
            f"string length {length} at byte {pos} exceeds the {len(body) - pos} bytes left"
        )
    if length == 0:
        return "", pos
    end = pos + length
    if body[end - 1] != 0:
        raise MessageDecodeError(f"string at byte {pos + 4} is not NUL-terminated")
    try:
        return bytes(body[pos : end - 1]).decode(), end
    except UnicodeDecodeError:
        raise MessageDecodeError(f"string at byte {pos + 4} is not UTF-8") from None


def _scalar_group_reader(fields: list[FieldSpec]) -> Callable[[memoryview, int, list[Any]], int]:
    unpacker = struct.Struct("<" + "".join(PRIMITIVE_FORMATS[f.base] for f in fields))
    align, size = _scalar_size(fields[0]), unpacker.size
    unpack_from = unpacker.unpack_from
    what = ", ".join(repr(f.name) for f in fields)

    def read_group(body: memoryview, pos: int, out: list[Any]) -> int:
        pos += (-pos) % align
        if pos + size > len(body):
            raise _truncated(what, pos, size, len(body) - pos)
        out.extend(unpack_from(body, pos))
        return pos + size

    return read_group


def _value_reader(field: FieldSpec) -> Reader:
    return _read_string if field.is_string else message_reader(field.base)


def _numeric_array_reader(field: FieldSpec) -> Reader:
    dtype = np.dtype("<" + PRIMITIVE_FORMATS[field.base])
    read_dtype = np.dtype(np.uint8) if dtype.kind == "b" else dtype
    itemsize, name, size = dtype.itemsize, field.name, field.size

    def read_array(body: memoryview, pos: int) -> tuple[Any, int]:
        count = size
        if count is None:
            count, pos = _read_count(body, pos, repr(name))
        if count == 0:
            return np.zeros(0, dtype=dtype), pos
        pos += (-pos) % itemsize
        nbytes = count * itemsize
        if nbytes > len(body) - pos:
            raise _truncated(f"{count} elements of {name!r}", pos, nbytes, len(body) - pos)
        values = np.frombuffer(body, dtype=read_dtype, count=count, offset=pos).copy()
        return (values != 0 if dtype.kind == "b" else values), pos + nbytes

    return read_array


def _bytes_reader(field: FieldSpec) -> Reader:
    name = field.name

    def read_bytes(body: memoryview, pos: int) -> tuple[Any, int]:
        count, pos = _read_count(body, pos, repr(name))
        if count > len(body) - pos:
            raise _truncated(f"{count} bytes of {name!r}", pos, count, len(body) - pos)
        return bytes(body[pos : pos + count]), pos + count

    return read_bytes


def _field_reader(field: FieldSpec) -> Reader:
    if field.is_primitive:
        if field.base in BYTE_TYPES and field.size is None:
            return _bytes_reader(field)
        return _numeric_array_reader(field)
    read_value = _value_reader(field)
    if not field.is_array:
        return read_value
    name, size = field.name, field.size

    def read_list(body: memoryview, pos: int) -> tuple[Any, int]:
        count = size
        if count is None:
            count, pos = _read_count(body, pos, repr(name))
            if count > len(body) - pos:  # every element takes at least one byte
                raise MessageDecodeError(
                    f"{name!r} claims {count} elements but only {len(body) - pos} bytes are left"
                )
        items = []
        for _ in range(count):
            item, pos = read_value(body, pos)
            items.append(item)
        return items, pos

    return read_list


def _as_step(reader: Reader) -> Callable[[memoryview, int, list[Any]], int]:
    def step(body: memoryview, pos: int, out: list[Any]) -> int:
        value, pos = reader(body, pos)
        out.append(value)
        return pos

    return step


@cache
def message_reader(full_name: str) -> Reader:
    """The compiled reader of a registered type: ``(payload, pos) -> (message, pos)``."""
    spec = REGISTRY[full_name]
    cls = spec.cls
    steps = tuple(
        _scalar_group_reader(g) if _is_scalar(g[0]) else _as_step(_field_reader(g[0]))
        for g in _groups(spec.fields)
    )

    def read_message(body: memoryview, pos: int) -> tuple[Any, int]:
        values: list[Any] = []
        for step in steps:
            pos = step(body, pos, values)
        return cls(*values), pos

    return read_message


def decode(type_name_or_cls: str | type, data: Buffer) -> Any:
    """Decode CDR bytes (with encapsulation header) as the given type.

    Raises :class:`MessageDecodeError` for anything that is not a well-formed message of that
    type: wrong header, truncation, lengths beyond the payload, invalid strings, trailing junk.
    """
    spec = spec_of(type_name_or_cls)
    name = spec.full_name
    if not isinstance(data, bytes | bytearray | memoryview):
        raise MessageDecodeError(f"{name}: expected bytes, got {type(data).__name__}")
    view = memoryview(data).cast("B")
    if len(view) < len(CDR_LE_HEADER):
        raise MessageDecodeError(f"{name}: {len(view)} bytes is too short for a CDR header")
    kind = bytes(view[:2])
    if kind != CDR_LE_HEADER[:2]:
        detail = "big-endian CDR is not supported" if kind == CDR_BE_KIND else "not CDR_LE"
        raise MessageDecodeError(
            f"{name}: encapsulation header {bytes(view[:4]).hex(' ')} ({detail}; "
            f"expected {CDR_LE_HEADER.hex(' ')})"
        )
    body = view[len(CDR_LE_HEADER) :]
    try:
        msg, pos = message_reader(name)(body, 0)
    except MessageDecodeError as exc:
        raise MessageDecodeError(f"{name}: {exc}") from None
    except (struct.error, ValueError, TypeError, IndexError, OverflowError) as exc:
        raise MessageDecodeError(f"{name}: malformed CDR ({exc})") from exc
    trailing = len(body) - pos
    if trailing > MAX_TRAILING_PADDING_BYTES:
        raise MessageDecodeError(f"{name}: {trailing} unexpected bytes after the message")
    return msg
