"""Malformed CDR (corrupt Zenoh payloads, damaged logs) raises only MessageDecodeError."""

from __future__ import annotations

import struct
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared import msgs
from tests.shared.test_msgs_samples import sample_messages

SAMPLES = sample_messages()
ENCODED = [(msgs.type_name(m), msgs.encode(m)) for m in SAMPLES]
TYPE_NAMES = sorted(msgs.MESSAGE_TYPES)


def _decode_or_reject(name: str, data: bytes) -> Any:
    try:
        return msgs.decode(name, data)
    except msgs.MessageDecodeError as exc:
        assert name in str(exc)
        return None


def test_every_strict_prefix_of_a_message_with_arrays_is_rejected() -> None:
    name, data = next(e for e in ENCODED if e[0] == "sensor_msgs/msg/JointState")
    for cut in range(len(data) - 1):
        with pytest.raises(msgs.MessageDecodeError):
            msgs.decode(name, data[:cut])


def test_truncated_scan_names_the_field() -> None:
    name, data = next(e for e in ENCODED if e[0] == "sensor_msgs/msg/LaserScan")
    with pytest.raises(msgs.MessageDecodeError, match=r"truncated.*ranges"):
        msgs.decode(name, data[:200])


def test_wrong_encapsulation_is_rejected() -> None:
    data = msgs.encode(msgs.Header(frame_id="odom"))
    with pytest.raises(msgs.MessageDecodeError, match="big-endian"):
        msgs.decode(msgs.Header, b"\x00\x00" + data[2:])
    with pytest.raises(msgs.MessageDecodeError, match="encapsulation"):
        msgs.decode(msgs.Header, b"\x12\x34" + data[2:])
    with pytest.raises(msgs.MessageDecodeError, match="too short"):
        msgs.decode(msgs.Header, b"\x00\x01")


def test_absurd_sequence_length_is_rejected_without_allocating() -> None:
    data = bytearray(msgs.encode(msgs.TFMessage()))
    data[4:8] = struct.pack("<I", 0xFFFF_FFFF)
    with pytest.raises(msgs.MessageDecodeError, match="transforms"):
        msgs.decode(msgs.TFMessage, bytes(data))


def test_trailing_junk_is_rejected() -> None:
    data = msgs.encode(msgs.Vector3(1, 2, 3))
    with pytest.raises(msgs.MessageDecodeError, match="unexpected bytes"):
        msgs.decode(msgs.Vector3, data + b"junk")


def test_invalid_utf8_is_rejected() -> None:
    data = msgs.encode(msgs.KeyValue(key="abc", value=""))
    with pytest.raises(msgs.MessageDecodeError, match="UTF-8"):
        msgs.decode(msgs.KeyValue, data.replace(b"abc", b"\xff\xfe\xfd"))


def test_bytes_of_another_type_are_rejected() -> None:
    with pytest.raises(msgs.MessageDecodeError):
        msgs.decode(msgs.LaserScan, msgs.encode(msgs.Vector3(1, 2, 3)))


@settings(max_examples=400, deadline=None)
@given(name=st.sampled_from(TYPE_NAMES), body=st.binary(max_size=300))
def test_random_bytes_never_raise_anything_else(name: str, body: bytes) -> None:
    _decode_or_reject(name, b"\x00\x01\x00\x00" + body)
    _decode_or_reject(name, body)


@settings(max_examples=400, deadline=None)
@given(
    index=st.integers(0, len(ENCODED) - 1),
    cut=st.integers(0, 10_000),
    flips=st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 255)), max_size=4),
)
def test_damaged_real_messages_never_raise_anything_else(
    index: int, cut: int, flips: list[tuple[int, int]]
) -> None:
    name, data = ENCODED[index]
    damaged = bytearray(data[: cut % (len(data) + 1)])
    for position, value in flips:
        if damaged:
            damaged[position % len(damaged)] = value
    _decode_or_reject(name, bytes(damaged))
