"""The fast Odometry pose reader gives what the reference decoder gives."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from server.flights.odometry_cdr import odometry_pose
from shared import msgs, se3
from shared.conversions import odometry_msg

finite = st.floats(-1e6, 1e6, allow_nan=False)


@given(
    stamp_ns=st.integers(0, (2**31 - 1) * 10**9),
    xyz=st.tuples(finite, finite, finite),
    rotvec=st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3)),
    frame=st.text(max_size=9),
    child=st.text(max_size=9),
)
def test_matches_the_reference_decoder(
    stamp_ns: int, xyz: tuple[float, float, float], rotvec: tuple[float, float, float],
    frame: str, child: str,
) -> None:  # fmt: skip
    msg = odometry_msg(stamp_ns, se3.from_rotvec_translation(np.array(rotvec), np.array(xyz)))
    msg.header.frame_id, msg.child_frame_id = frame, child
    payload = msgs.encode(msg)
    ref = msgs.decode("nav_msgs/msg/Odometry", payload)
    p, q = ref.pose.pose.position, ref.pose.pose.orientation
    assert odometry_pose(payload) == (ref.header.stamp.to_ns(), p.x, p.y, p.z, q.x, q.y, q.z, q.w)


def test_a_truncated_payload_raises() -> None:
    payload = msgs.encode(odometry_msg(1, np.eye(4)))
    with pytest.raises(ValueError):
        odometry_pose(payload[:20])
