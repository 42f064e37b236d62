"""The stamp and pose of a ``/tam/pose`` payload (``nav_msgs/msg/Odometry``), for flight stats.

Decoding whole messages costs ~65 µs each (two 6×6 covariances), which makes the stats of a
30-minute flight take seconds; :func:`shared.cdr_fields.odometry_stamp_pose` reads just the
stamp and pose (and decodes in full anything irregular).
"""

from __future__ import annotations

from shared import msgs
from shared.cdr_fields import odometry_stamp_pose

PoseRow = tuple[int, float, float, float, float, float, float, float]
"""``(stamp_ns, x, y, z, qx, qy, qz, qw)``: header stamp, position (m), quaternion xyzw."""


def odometry_pose(payload: bytes) -> PoseRow:
    """The stamp and pose of an Odometry payload; ``ValueError`` if it does not decode."""
    try:
        stamp_ns, row = odometry_stamp_pose(payload)
    except msgs.MessageDecodeError as exc:
        raise ValueError(str(exc)) from None
    return (stamp_ns, *row)
