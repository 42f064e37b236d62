"""Poses of many ``nav_msgs/msg/Odometry`` payloads at once (opening a replay reads ~100 000).

Only the stamp, the position and the orientation are taken, straight from the little-endian CDR
bytes, vectorised over all payloads (the layout ``shared.msgs`` writes: primitives aligned to
their size from the end of the 4-byte encapsulation header; two strings before the pose).
Anything else — big-endian, truncated — goes through :func:`shared.msgs.decode`, so the result
is what the full decoder gives (tests/server/replay/test_poses.py checks both).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from shared import msgs
from shared.timeutil import NS_PER_S

ODOMETRY_TYPE = "nav_msgs/msg/Odometry"
ENCAPSULATION_BYTES = 4
CDR_LE_KIND = 1
"""Second byte of the encapsulation header for little-endian plain CDR."""
STAMP_BYTES = 8
POSE_DOUBLES = 7
"""position x, y, z, orientation x, y, z, w."""

IntArray = npt.NDArray[np.int64]


def _u32_at(raw: npt.NDArray[np.uint8], at: IntArray) -> IntArray:
    idx = at[:, None] + np.arange(4)[None, :]
    return raw[idx].reshape(-1).view("<u4").astype(np.int64)


def odometry_poses(
    payloads: Sequence[bytes],
) -> tuple[IntArray, npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """``(stamp_ns (N,), position (N, 3), q_xyzw (N, 4))`` of Odometry payloads.

    Raises :class:`shared.msgs.MessageError` for a payload the full decoder rejects.
    """
    n = len(payloads)
    stamps = np.zeros(n, np.int64)
    poses = np.zeros((n, POSE_DOUBLES), np.float64)
    if n == 0:
        return stamps, poses[:, :3], poses[:, 3:]
    lengths = np.fromiter((len(p) for p in payloads), np.int64, n)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    # Pad so that every gather below stays inside the buffer; bounds are checked per payload.
    pad = ENCAPSULATION_BYTES + 8 * POSE_DOUBLES + 64
    raw = np.frombuffer(b"".join(payloads) + bytes(pad), np.uint8)
    body = starts + ENCAPSULATION_BYTES
    ok = (lengths >= ENCAPSULATION_BYTES + STAMP_BYTES + 8) & (raw[starts + 1] == CDR_LE_KIND)
    ok &= raw[starts] == 0
    pos = np.full(n, STAMP_BYTES, np.int64)
    for _ in range(2):  # header.frame_id, then child_frame_id
        pos += (-pos) % 4
        ok &= ENCAPSULATION_BYTES + pos + 4 <= lengths
        size = np.where(ok, _u32_at(raw, np.where(ok, body + pos, 0)), 0)
        ok &= size < lengths
        pos += 4 + size
    pos += (-pos) % 8
    ok &= ENCAPSULATION_BYTES + pos + 8 * POSE_DOUBLES <= lengths
    fast = np.flatnonzero(ok)
    if len(fast):
        sec = _u32_at(raw, body[fast]).astype(np.int64)
        sec = np.where(sec >= 2**31, sec - 2**32, sec)  # int32 seconds
        stamps[fast] = sec * NS_PER_S + _u32_at(raw, body[fast] + 4)
        idx = (body[fast] + pos[fast])[:, None] + np.arange(8 * POSE_DOUBLES)[None, :]
        poses[fast] = raw[idx].reshape(-1).view("<f8").reshape(-1, POSE_DOUBLES)
    for i in np.flatnonzero(~ok).tolist():
        msg = msgs.decode(ODOMETRY_TYPE, payloads[i])
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        poses[i] = (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
        stamps[i] = msg.header.stamp.to_ns()
    return stamps, poses[:, :3].copy(), poses[:, 3:].copy()
