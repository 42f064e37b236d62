"""The fast field readers of ``tam process`` agree with the full decoder, and fail like it."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from shared import conversions as conv
from shared import msgs, se3
from shared.cdr_fields import (
    imu_stamp_angular_velocity,
    joint_stamp_position,
    odometry_stamp_pose,
    path_frame_stamps_poses,
    pose_stamped_stamp_pose,
)

stamps = st.integers(min_value=0, max_value=2**31 * 10**9 - 1)
floats = st.floats(allow_nan=False, allow_infinity=False, width=64)
frame_ids = st.text(max_size=12)


@given(stamps, floats, floats, st.lists(st.text(max_size=8), max_size=3), frame_ids)
def test_joint_state_fields_equal_the_decoded_message(
    stamp_ns: int, angle: float, speed: float, names: list[str], frame: str
) -> None:
    msg = conv.joint_state_msg(stamp_ns, angle, speed)
    msg.name, msg.header.frame_id = names, frame
    assert joint_stamp_position(msgs.encode(msg)) == (stamp_ns, angle)


def test_joint_state_without_position() -> None:
    msg = conv.joint_state_msg(5, 1.0, 2.0)
    msg.position = np.zeros(0)
    assert joint_stamp_position(msgs.encode(msg)) == (5, None)


@given(stamps, st.lists(floats, min_size=6, max_size=6), frame_ids)
def test_pose_fields_equal_the_decoded_message(
    stamp_ns: int, values: list[float], frame: str
) -> None:
    T = se3.from_rotvec_translation(np.clip(values[:3], -3, 3), values[3:])
    odom = conv.odometry_msg(stamp_ns, T, np.zeros(3), np.zeros(3))
    odom.child_frame_id = frame
    stamped = conv.pose_stamped_msg(stamp_ns, T)
    for fields, msg, pose in (
        (odometry_stamp_pose, odom, odom.pose.pose),
        (pose_stamped_stamp_pose, stamped, stamped.pose),
    ):
        p, q = pose.position, pose.orientation
        assert fields(msgs.encode(msg)) == (stamp_ns, (p.x, p.y, p.z, q.x, q.y, q.z, q.w))


@given(stamps, st.lists(floats, min_size=6, max_size=6), frame_ids)
def test_imu_angular_velocity_equals_the_decoded_message(
    stamp_ns: int, values: list[float], frame: str
) -> None:
    R = se3.from_rotvec_translation(np.clip(values[3:], -3, 3), np.zeros(3))[:3, :3]
    msg = conv.imu_msg(stamp_ns, R, values[:3], [0.0, 0.0, 9.81])
    msg.header.frame_id = frame
    w = msg.angular_velocity
    assert imu_stamp_angular_velocity(msgs.encode(msg)) == (stamp_ns, (w.x, w.y, w.z))


def _path(stamps_ns: list[int], frame: str, pose_frames: list[str]) -> msgs.Path:
    poses = []
    for i, (t, pose_frame) in enumerate(zip(stamps_ns, pose_frames, strict=True)):
        T = se3.from_rotvec_translation([0.0, 0.0, 0.1 * i], [i, -i, 2])
        pose = conv.pose_stamped_msg(t, T)
        pose.header.frame_id = pose_frame
        poses.append(pose)
    return msgs.Path(header=conv.header(stamps_ns[-1] if stamps_ns else 0, frame), poses=poses)


@given(st.lists(stamps, max_size=60), frame_ids, st.data())
def test_path_fields_equal_the_decoded_message(
    stamps_ns: list[int], frame: str, data: st.DataObject
) -> None:
    pose_frames = data.draw(st.lists(frame_ids, min_size=len(stamps_ns), max_size=len(stamps_ns)))
    msg = _path(stamps_ns, frame, pose_frames)
    rows = []
    for stamped in msg.poses:
        p, q = stamped.pose.position, stamped.pose.orientation
        rows.append((p.x, p.y, p.z, q.x, q.y, q.z, q.w))
    assert path_frame_stamps_poses(msgs.encode(msg)) == (frame, stamps_ns, rows)


@pytest.mark.parametrize(
    ("reader", "msg"),
    [
        (joint_stamp_position, conv.joint_state_msg(1, 0.5, 3.0)),
        (odometry_stamp_pose, conv.odometry_msg(1, np.eye(4), np.zeros(3), np.zeros(3))),
        (pose_stamped_stamp_pose, conv.pose_stamped_msg(1, np.eye(4))),
        (imu_stamp_angular_velocity, conv.imu_msg(1, np.eye(3), [0.1, 0.2, 0.3], [0, 0, 9.8])),
        (path_frame_stamps_poses, _path([1, 2, 3], "odom", ["odom"] * 3)),
    ],
)
def test_damaged_payloads_fail_as_the_decoder_does(reader: object, msg: msgs.Message) -> None:
    data = msgs.encode(msg)
    for bad in (data[:-3], data + b"\x00" * 8, b"\x00\x00" + data[2:], data[:10]):
        with pytest.raises(msgs.MessageDecodeError):
            msgs.decode(type(msg), bad)
        with pytest.raises(msgs.MessageDecodeError):
            reader(bad)  # type: ignore[operator]
