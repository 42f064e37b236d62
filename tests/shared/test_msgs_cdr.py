"""The codec against mcap_ros2's generic serializer: same bytes, same values, both directions."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic

from shared import msgs
from tests.shared.test_msgs_samples import STAMP_NS, sample_messages, to_plain

SAMPLES = sample_messages()


def _id(msg: Any) -> str:
    return type(msg).__name__


def _reference_encode(msg: Any) -> bytes:
    name = msgs.type_name(msg)
    encoders = serialize_dynamic(name, msgs.schema_text(name))
    return bytes(encoders[name](to_plain(msg)))


def test_every_type_has_a_sample() -> None:
    assert {msgs.type_name(m) for m in SAMPLES} == set(msgs.MESSAGE_TYPES)


@pytest.mark.parametrize("msg", SAMPLES, ids=_id)
def test_encode_matches_mcap_ros2_byte_for_byte(msg: Any) -> None:
    assert msgs.encode(msg) == _reference_encode(msg)


@pytest.mark.parametrize("msg", SAMPLES, ids=_id)
def test_round_trip(msg: Any) -> None:
    decoded = msgs.decode(msgs.type_name(msg), msgs.encode(msg))
    assert decoded == msg
    assert type(decoded) is type(msg)


@pytest.mark.parametrize("msg", SAMPLES, ids=_id)
def test_decodes_bytes_written_by_mcap_ros2(msg: Any) -> None:
    assert msgs.decode(type(msg), _reference_encode(msg)) == msg


@pytest.mark.parametrize("msg", SAMPLES, ids=_id)
def test_mcap_ros2_decodes_our_bytes(msg: Any) -> None:
    name = msgs.type_name(msg)
    theirs = generate_dynamic(name, msgs.schema_text(name))[name](msgs.encode(msg))
    # Re-encoding their decoded object with their encoder gives our bytes back.
    assert _reference_encode_obj(name, theirs) == msgs.encode(msg)


def _reference_encode_obj(name: str, obj: Any) -> bytes:
    return bytes(serialize_dynamic(name, msgs.schema_text(name))[name](_plain_dynamic(obj)))


def _plain_dynamic(obj: Any) -> Any:
    """mcap_ros2's decoded objects (slots, arrays as lists or bytes) as dicts."""
    if hasattr(obj, "__slots__"):
        return {k: _plain_dynamic(getattr(obj, k)) for k in obj.__slots__}
    if isinstance(obj, list | tuple):
        return [_plain_dynamic(v) for v in obj]
    return obj


def test_scan_fields_decode_as_numpy_with_nan_and_inf() -> None:
    scan = next(m for m in SAMPLES if isinstance(m, msgs.LaserScan))
    decoded = msgs.decode("sensor_msgs/LaserScan", msgs.encode(scan))
    assert decoded.ranges.dtype == np.float32
    assert decoded.ranges.shape == (1081,)
    assert np.isinf(decoded.ranges[3]) and np.isnan(decoded.ranges[7])
    decoded.ranges[0] = 1.0  # decoded arrays are writable copies


def test_encapsulation_header_and_time_conversion() -> None:
    data = msgs.encode(msgs.Header(stamp=msgs.Time.from_ns(STAMP_NS)))
    assert data[:4] == b"\x00\x01\x00\x00"
    assert msgs.decode(msgs.Header, data).stamp.to_ns() == STAMP_NS


def test_defaults_follow_ros() -> None:
    assert msgs.Quaternion().w == 1.0
    assert msgs.PoseWithCovariance().covariance.shape == (36,)
    assert msgs.Imu().orientation_covariance.shape == (9,)
    assert msgs.Header().stamp.to_ns() == 0


def test_type_names() -> None:
    assert msgs.type_name(msgs.LaserScan) == "sensor_msgs/msg/LaserScan"
    assert msgs.type_name(msgs.Odometry()) == "nav_msgs/msg/Odometry"
    assert msgs.type_name("tf2_msgs/TFMessage") == "tf2_msgs/msg/TFMessage"
    with pytest.raises(msgs.UnknownMessageTypeError):
        msgs.type_name("std_msgs/msg/Float64MultiArray")


def test_schema_text_lists_each_dependency_once() -> None:
    text = msgs.schema_text("nav_msgs/msg/Odometry")
    assert text.startswith("std_msgs/Header header\n")
    for dependency in ("std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Vector3"):
        assert text.count(f"\nMSG: {dependency}\n") == 1


def test_wrong_fixed_array_length_is_an_encode_error() -> None:
    bad = msgs.PoseWithCovariance(covariance=np.zeros(35))
    with pytest.raises(msgs.MessageEncodeError, match="covariance"):
        msgs.encode(bad)


def test_out_of_range_integer_is_an_encode_error() -> None:
    with pytest.raises(msgs.MessageEncodeError, match="builtin_interfaces/msg/Time"):
        msgs.encode(msgs.Time(sec=2**31))
