"""SCIP 2.0 codec: the spec's published examples, round trips, and garbage never crashes."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.drivers.hokuyo import scip


def test_published_encoding_examples() -> None:
    assert scip.decode_int(b"CB") == 1234
    assert scip.decode_int(b"1Dh") == 5432
    assert scip.decode_int(b"m2@0") == 16000000
    assert scip.encode_int(1234, 2) == b"CB"
    assert scip.encode_int(5432, 3) == b"1Dh"
    assert scip.encode_int(16000000, 4) == b"m2@0"


def test_published_status_checksums() -> None:
    assert scip.encode_status("00") == b"00P"
    assert scip.encode_status("99") == b"99b"
    assert scip.parse_reply(b"MD0000108000000\n99b\n").status == "99"


def test_info_line_checksum_covers_key_and_value_only() -> None:
    lines = scip.encode_info({"MODL": "UTM-30LX", "DMIN": "23"}).split(b"\n")[:-1]
    assert lines[1] == b"DMIN:23;" + bytes((scip.checksum(b"DMIN:23"),))
    assert scip.parse_info(lines) == {"MODL": "UTM-30LX", "DMIN": "23"}
    spoiled = [lines[0][:-1] + b"!", lines[1]]
    with pytest.raises(scip.ChecksumError):
        scip.parse_info(spoiled)


def test_three_char_values_straddle_line_breaks() -> None:
    values = np.arange(1081, dtype=np.int64) * 55
    block = scip.encode_measurement(123456, values, 3)
    lines = block.split(b"\n")[:-1]
    assert all(len(line) <= scip.DATA_LINE_CHARS + 1 for line in lines)
    assert (len(lines[1]) - 1) % 3 != 0  # 64 chars per line: values do straddle
    stamp, decoded = scip.parse_measurement(scip.Reply(b"GD", "00", tuple(lines)), 3)
    assert stamp == 123456
    np.testing.assert_array_equal(decoded, values)


def test_a_spoiled_data_line_is_refused() -> None:
    block = bytearray(scip.encode_measurement(5, np.full(1081, 1000), 3))
    block[70] = ord("0") if block[70] != ord("0") else ord("1")
    lines = bytes(block).split(b"\n")[:-1]
    with pytest.raises(scip.ChecksumError):
        scip.parse_measurement(scip.Reply(b"GD", "00", tuple(lines)), 3)


@given(st.lists(st.integers(0, (1 << 18) - 1), max_size=200))
def test_array_round_trip(values: list[int]) -> None:
    out = scip.decode_array(scip.encode_array(values, 3), 3)
    assert out.tolist() == values


@settings(max_examples=300)
@given(st.binary(max_size=400), st.sampled_from([2, 3, 4]))
def test_garbage_raises_only_scip_errors(data: bytes, n_chars: int) -> None:
    for call in (
        lambda: scip.parse_reply(data),
        lambda: scip.parse_info(data.split(b"\n")),
        lambda: scip.parse_measurement(scip.parse_reply(data), n_chars),
        lambda: scip.decode_array(data, n_chars),
        lambda: scip.decode_int(data),
    ):
        with contextlib.suppress(scip.ScipError):
            call()
