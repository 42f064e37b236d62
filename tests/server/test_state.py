"""DroneRegistry without HTTP: trajectories, sweeps, status, listeners, and the ingest's
latest-wins slot, websocket feed throttling."""

from __future__ import annotations

import asyncio
import contextlib
import time
from typing import Any

import numpy as np
import pytest

from server.live import ClientFeed
from server.state import EVENT_OFFLINE, EVENT_ONLINE, DroneRegistry
from server.trajectory import Trajectory
from shared import msgs, se3
from shared.conversions import header, odometry_msg
from shared.pointcloud import PointCloudFormatError, pointcloud2_xyz
from shared.topics import TOPIC_FC_ODOMETRY, TOPIC_TAM_POSE, TOPIC_TAM_SWEEP

T0_NS = 1_765_000_000_000_000_000
MS_NS = 1_000_000


def _cloud(points: np.ndarray, extra_field: bool = True) -> msgs.PointCloud2:
    """float32 x, y, z (+ an intensity the server ignores), 16-byte points."""
    n = len(points)
    data = np.zeros((n, 4), dtype="<f4")
    data[:, :3] = points
    data[:, 3] = 7.0
    fields = [
        msgs.PointField(name=name, offset=4 * i, datatype=msgs.PointField.FLOAT32, count=1)
        for i, name in enumerate(("x", "y", "z", "intensity") if extra_field else ("x", "y", "z"))
    ]
    return msgs.PointCloud2(
        header=header(T0_NS, "odom"),
        height=1,
        width=n,
        fields=fields,
        point_step=16,
        row_step=16 * n,
        data=data.tobytes(),
        is_dense=True,
    )


def test_sweep_points_decoded_as_float32_n_by_3() -> None:
    rng = np.random.default_rng(0)
    points = rng.uniform(-50, 50, size=(5000, 3)).astype(np.float32)
    decoded = msgs.decode("sensor_msgs/msg/PointCloud2", msgs.encode(_cloud(points)))
    registry = DroneRegistry()
    registry.handle_message("d1", TOPIC_TAM_SWEEP, decoded, T0_NS)
    state = registry.drone("d1")
    assert state is not None and state.sweep is not None
    points_odom = state.sweep.points_odom
    assert points_odom.dtype == np.float32 and points_odom.shape == (5000, 3)
    np.testing.assert_array_equal(points_odom, points)


def test_cloud_without_float32_xyz_is_refused_and_state_unchanged() -> None:
    cloud = _cloud(np.zeros((3, 3), dtype=np.float32))
    cloud.fields[1].datatype = msgs.PointField.FLOAT64
    with pytest.raises(PointCloudFormatError):
        pointcloud2_xyz(cloud)
    short = _cloud(np.zeros((3, 3), dtype=np.float32))
    short.data = short.data[:-1]
    registry = DroneRegistry()
    with pytest.raises(ValueError):
        registry.handle_message("d1", TOPIC_TAM_SWEEP, short, T0_NS)
    assert registry.drone("d1") is None


def test_trajectory_decimated_to_10_hz_and_bounded() -> None:
    trajectory = Trajectory(rate_hz=10.0, capacity=50)
    for k in range(1000):  # 100 Hz for 10 s
        trajectory.append(T0_NS + k * 10 * MS_NS, [k, 0.0, 0.0])
    assert len(trajectory) == 50
    times = trajectory.times_ns()
    np.testing.assert_array_equal(np.diff(times), 100 * MS_NS)
    assert trajectory.positions()[-1, 0] == 990.0


def test_pose_and_ro_trajectories_kept_apart() -> None:
    registry = DroneRegistry()
    for k in range(30):  # 20 Hz for 1.5 s
        t_ns = T0_NS + k * 50 * MS_NS
        T = se3.from_translation_quaternion([k * 0.1, 0, 1], [0, 0, 0, 1])
        registry.handle_message("d1", TOPIC_TAM_POSE, odometry_msg(t_ns, T), 0)
        T_ro = se3.from_translation_quaternion([k * 0.1 + 0.5, 0, 1], [0, 0, 0, 1])
        registry.handle_message("d1", TOPIC_FC_ODOMETRY, odometry_msg(t_ns, T_ro), 0)
    state = registry.drone("d1")
    assert state is not None
    assert len(state.trajectory) == 15 and len(state.ro_trajectory) == 15
    offset_m = state.ro_trajectory.positions() - state.trajectory.positions()
    np.testing.assert_allclose(offset_m, [[0.5, 0.0, 0.0]] * 15)
    assert state.messages == {TOPIC_TAM_POSE: 30, TOPIC_FC_ODOMETRY: 30}


def test_listeners_see_online_update_and_offline_in_order() -> None:
    registry = DroneRegistry(offline_after_s=0.05)
    events: list[tuple[str, str]] = []
    remove = registry.add_listener(lambda drone, topic, msg: events.append((drone, topic)))

    def broken(drone: str, topic: str, msg: Any) -> None:
        raise RuntimeError("a failing listener harms nobody")

    registry.add_listener(broken)
    registry.handle_message("d1", TOPIC_TAM_POSE, odometry_msg(T0_NS, np.eye(4)), time.time_ns())
    assert registry.check_offline() == []
    assert registry.check_offline(time.monotonic_ns() + 10**9) == ["d1"]
    assert events == [("d1", EVENT_ONLINE), ("d1", TOPIC_TAM_POSE), ("d1", EVENT_OFFLINE)]
    remove()
    registry.set_alive("d1", True)
    assert len(events) == 3
    state = registry.drone("d1")
    assert state is not None and state.online


def test_client_feed_throttles_poses_and_never_starves_status() -> None:
    async def run() -> tuple[list[dict[str, Any]], float]:
        feed = ClientFeed(pose_rate_hz=10.0)
        sent: list[dict[str, Any]] = []

        async def consume() -> None:
            while True:
                sent.extend(await feed.next_batch())

        consumer = asyncio.create_task(consume())
        start = time.monotonic()
        for k in range(500):  # ~1 kHz of poses for ~0.5 s, one status among them
            feed.push({"type": "pose", "drone": "d1", "k": k})
            if k == 250:
                feed.push({"type": "status", "drone": "d1", "k": k})
            assert feed.pending() <= 2
            await asyncio.sleep(0.001)
        await asyncio.sleep(0.15)  # let the last pose become due
        consumer.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await consumer
        return sent, time.monotonic() - start

    sent, elapsed_s = asyncio.run(run())
    poses = [e for e in sent if e["type"] == "pose"]
    assert [e["k"] for e in sent if e["type"] == "status"] == [250]
    assert 2 <= len(poses) <= elapsed_s * 10.0 + 1
    assert poses[-1]["k"] == 499  # the latest pose wins
