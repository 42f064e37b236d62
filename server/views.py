"""JSON views of the drone state (DESIGN §8), shared by the REST routes and the websocket."""

from __future__ import annotations

from typing import Any

from server.state import DroneState, PoseSample
from shared.conversions import FRAME_ODOM
from shared.timeutil import NS_PER_S


def pose_json(pose: PoseSample | None) -> dict[str, Any] | None:
    """``{"t", "position": [x, y, z], "orientation_wxyz": [w, x, y, z], "frame": "odom"}``."""
    if pose is None:
        return None
    x, y, z, w = pose.q_xyzw.tolist()
    return {
        "t": pose.stamp_ns / NS_PER_S,
        "position": pose.position_xyz.tolist(),
        "orientation_wxyz": [w, x, y, z],
        "frame": FRAME_ODOM,
    }


def drone_json(state: DroneState) -> dict[str, Any]:
    """One entry of ``GET /api/drones``: ``{"id", "online", "last_seen", "pose", "status"}``."""
    return {
        "id": state.id,
        "online": state.online,
        "last_seen": state.last_seen,
        "pose": pose_json(state.pose),
        "status": state.status,
    }
