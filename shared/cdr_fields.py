"""The few fields ``tam process`` and the flight stats need, read straight from CDR bytes.

A 60 s log holds ~9,000 ``JointState`` and ~6,000 ``Odometry`` messages of which processing uses
only the stamp and one angle or one pose; building every message object costs more than the
odometry of a sweep. These readers walk the CDR layout (ROS 2 little-endian XCDR1, alignment
relative to the byte after the 4-byte encapsulation header) to those fields only. Any payload they
cannot walk cleanly (other encapsulation, lengths past the end, a size that does not add up
exactly) is decoded by :func:`shared.msgs.decode`, so a malformed one fails with the same error as
everywhere else; only the *contents* of the skipped strings (frame ids, joint names) go unchecked.
"""

from __future__ import annotations

import struct

from shared import msgs
from shared.timeutil import NS_PER_S

_HEADER = 4
"""Encapsulation header bytes (``00 01 00 00``)."""
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_F64 = struct.Struct("<d")
_POSE = struct.Struct("<7d")
_CDR_LE = b"\x00\x01"
_ODOMETRY_TAIL = (7 + 36 + 6 + 36) * 8
"""Bytes after ``child_frame_id``: pose, its covariance, twist, its covariance (float64)."""
_POSE_BYTES = 7 * 8

PoseRow = tuple[float, float, float, float, float, float, float]
"""Position x, y, z (m) and orientation x, y, z, w."""


class _Unwalkable(Exception):
    """Not the plain layout this module reads: decode the whole message instead."""


def _align(pos: int, n: int) -> int:
    return pos + (-(pos - _HEADER)) % n


def _skip_string(data: bytes, pos: int) -> int:
    pos = _align(pos, 4)
    (length,) = _U32.unpack_from(data, pos)
    end = pos + 4 + length
    if end > len(data):
        raise _Unwalkable
    return end


def _skip_f64_sequence(data: bytes, pos: int) -> tuple[int | None, int]:
    """(offset of the first element or None if empty, offset after the sequence)."""
    pos = _align(pos, 4)
    (count,) = _U32.unpack_from(data, pos)
    pos += 4
    if count == 0:
        return None, pos
    first = _align(pos, 8)
    return first, first + 8 * count


def _stamp_and_end_of_header(data: bytes) -> tuple[int, int]:
    if data[:2] != _CDR_LE or len(data) < _HEADER + 12:
        raise _Unwalkable
    sec, nanosec = _STAMP.unpack_from(data, _HEADER)
    return sec * NS_PER_S + nanosec, _skip_string(data, _HEADER + 8)


def joint_stamp_position(data: bytes) -> tuple[int, float | None]:
    """``JointState`` → (header stamp ns, ``position[0]`` rad, None if there is no position)."""
    try:
        stamp_ns, pos = _stamp_and_end_of_header(data)
        pos = _align(pos, 4)
        (names,) = _U32.unpack_from(data, pos)
        pos += 4
        if names > len(data):
            raise _Unwalkable
        for _ in range(names):
            pos = _skip_string(data, pos)
        position_pos, pos = _skip_f64_sequence(data, pos)
        for _ in range(2):  # velocity, effort
            _, pos = _skip_f64_sequence(data, pos)
        if pos != len(data):
            raise _Unwalkable
        if position_pos is None:
            return stamp_ns, None
        return stamp_ns, _F64.unpack_from(data, position_pos)[0]
    except (_Unwalkable, struct.error):
        msg = msgs.decode(msgs.JointState, data)
        return msg.header.stamp.to_ns(), float(msg.position[0]) if msg.position.size else None


def odometry_stamp_pose(data: bytes) -> tuple[int, PoseRow]:
    """``nav_msgs/Odometry`` → (header stamp ns, pose row)."""
    try:
        stamp_ns, pos = _stamp_and_end_of_header(data)
        pos = _align(_skip_string(data, pos), 8)  # after child_frame_id
        if pos + _ODOMETRY_TAIL != len(data):
            raise _Unwalkable
        return stamp_ns, _POSE.unpack_from(data, pos)
    except (_Unwalkable, struct.error):
        msg = msgs.decode(msgs.Odometry, data)
        return msg.header.stamp.to_ns(), _row(msg.pose.pose)


_VEC3 = struct.Struct("<3d")
_IMU_TAIL = (4 + 9 + 3 + 9 + 3 + 9) * 8
"""Bytes after the header: orientation, its covariance, angular velocity, its covariance,
linear acceleration, its covariance (float64)."""
_IMU_ANGULAR_VELOCITY = (4 + 9) * 8


def imu_stamp_angular_velocity(data: bytes) -> tuple[int, tuple[float, float, float]]:
    """``sensor_msgs/Imu`` → (header stamp ns, angular velocity x, y, z rad/s)."""
    try:
        stamp_ns, pos = _stamp_and_end_of_header(data)
        pos = _align(pos, 8)
        if pos + _IMU_TAIL != len(data):
            raise _Unwalkable
        x, y, z = _VEC3.unpack_from(data, pos + _IMU_ANGULAR_VELOCITY)
        return stamp_ns, (x, y, z)
    except (_Unwalkable, struct.error):
        msg = msgs.decode(msgs.Imu, data)
        w = msg.angular_velocity
        return msg.header.stamp.to_ns(), (w.x, w.y, w.z)


def pose_stamped_stamp_pose(data: bytes) -> tuple[int, PoseRow]:
    """``geometry_msgs/PoseStamped`` → (header stamp ns, pose row)."""
    try:
        stamp_ns, pos = _stamp_and_end_of_header(data)
        pos = _align(pos, 8)
        if pos + _POSE_BYTES != len(data):
            raise _Unwalkable
        return stamp_ns, _POSE.unpack_from(data, pos)
    except (_Unwalkable, struct.error):
        msg = msgs.decode(msgs.PoseStamped, data)
        return msg.header.stamp.to_ns(), _row(msg.pose)


def path_frame_stamps_poses(data: bytes) -> tuple[str, list[int], list[PoseRow]]:
    """``nav_msgs/Path`` → (header frame id, each pose's stamp ns, pose rows): ~6× faster than
    decoding the message (a 30-min flight's 1,800 refined paths)."""
    try:
        if data[:2] != _CDR_LE or len(data) < _HEADER + 12:
            raise _Unwalkable
        frame_at = _align(_HEADER + 8, 4)
        (length,) = _U32.unpack_from(data, frame_at)
        pos = _skip_string(data, _HEADER + 8)
        if length == 0 or data[pos - 1] != 0:
            raise _Unwalkable
        frame = data[frame_at + 4 : pos - 1].decode("utf-8")
        pos = _align(pos, 4)
        (count,) = _U32.unpack_from(data, pos)
        pos += 4
        if count * (12 + _POSE_BYTES) > len(data) - pos:
            raise _Unwalkable
        stamps: list[int] = []
        rows: list[PoseRow] = []
        for _ in range(count):
            pos = _align(pos, 4)
            sec, nanosec = _STAMP.unpack_from(data, pos)
            pos = _align(_skip_string(data, pos + 8), 8)
            rows.append(_POSE.unpack_from(data, pos))
            stamps.append(sec * NS_PER_S + nanosec)
            pos += _POSE_BYTES
        if pos != len(data):
            raise _Unwalkable
        return frame, stamps, rows
    except (_Unwalkable, struct.error, UnicodeDecodeError):
        msg = msgs.decode(msgs.Path, data)
        poses = msg.poses
        return (
            msg.header.frame_id,
            [q.header.stamp.to_ns() for q in poses],
            [_row(q.pose) for q in poses],
        )


def _row(pose: msgs.Pose) -> PoseRow:
    p, q = pose.position, pose.orientation
    return (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
