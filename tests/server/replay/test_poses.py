"""Poses read straight from Odometry bytes equal what the full CDR decoder gives."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from server.replay.poses import odometry_poses
from shared import msgs
from shared.conversions import odometry_msg
from shared.se3 import from_rotvec_translation

finite = st.floats(-1e4, 1e4, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.integers(0, (2**31 - 1) * 10**9),
            st.tuples(finite, finite, finite),
            st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3)),
            st.text(max_size=9),
            st.text(max_size=9),
        ),
        min_size=1,
        max_size=8,
    )
)
def test_fast_poses_equal_the_decoder(items: list) -> None:  # type: ignore[type-arg]
    payloads = []
    for stamp, xyz, rotvec, frame, child in items:
        msg = odometry_msg(stamp, from_rotvec_translation(rotvec, xyz))
        msg.header.frame_id, msg.child_frame_id = frame, child
        payloads.append(msgs.encode(msg))
    stamps, position, q_xyzw = odometry_poses(payloads)
    for i, data in enumerate(payloads):
        msg = msgs.decode("nav_msgs/msg/Odometry", data)
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        assert stamps[i] == msg.header.stamp.to_ns()
        assert position[i].tolist() == [p.x, p.y, p.z]
        assert q_xyzw[i].tolist() == [q.x, q.y, q.z, q.w]


def test_truncated_payload_raises_like_the_decoder() -> None:
    good = msgs.encode(odometry_msg(5, np.eye(4)))
    with pytest.raises(msgs.MessageError):
        odometry_poses([good, good[:30]])
