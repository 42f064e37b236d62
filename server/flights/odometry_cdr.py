"""Fast read of the pose in a CDR ``nav_msgs/msg/Odometry`` (the flight library's /tam/pose).

Decoding whole messages with :func:`shared.msgs.decode` costs ~65 µs each (two 6×6
covariances), which makes the stats of a 30-minute flight take seconds; the library only needs
the stamp and the pose, which sit right after the two frame-id strings. Anything that is not
little-endian plain CDR falls back to :func:`shared.msgs.decode` (the reference, tested equal).
"""

from __future__ import annotations

import struct

from shared import msgs
from shared.timeutil import NS_PER_S

CDR_LE_HEADER = b"\x00\x01"
ENCAPSULATION_BYTES = 4
ODOMETRY_TYPE = "nav_msgs/msg/Odometry"
_STAMP = struct.Struct("<iI")
_LENGTH = struct.Struct("<I")
_POSE = struct.Struct("<7d")

PoseRow = tuple[int, float, float, float, float, float, float, float]
"""``(stamp_ns, x, y, z, qx, qy, qz, qw)``: header stamp, position (m), quaternion xyzw."""


def _skip_string(body: memoryview, pos: int) -> int:
    pos = (pos + 3) & ~3
    (length,) = _LENGTH.unpack_from(body, pos)
    return pos + 4 + length


def odometry_pose(payload: bytes) -> PoseRow:
    """The stamp and pose of an Odometry payload; raises :class:`shared.msgs.MessageError`
    (or ``ValueError``) if it does not decode."""
    if payload[:2] == CDR_LE_HEADER:
        body = memoryview(payload)[ENCAPSULATION_BYTES:]
        try:
            sec, nanosec = _STAMP.unpack_from(body, 0)
            pos = _skip_string(body, _STAMP.size)
            pos = _skip_string(body, pos)
            pos = (pos + 7) & ~7
            values = _POSE.unpack_from(body, pos)
        except struct.error as exc:
            raise ValueError(f"truncated Odometry: {exc}") from None
        return (sec * NS_PER_S + nanosec, *values)
    msg = msgs.decode(ODOMETRY_TYPE, payload)
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    return (msg.header.stamp.to_ns(), p.x, p.y, p.z, q.x, q.y, q.z, q.w)
