"""A refined flight replays with its refined poses: the trail, the seek and the playback's
/tam/pose messages carry them where the refined trajectory covers the stamps, and a new refine
opens a new timeline."""

from __future__ import annotations

import asyncio
import os
from pathlib import Path

import numpy as np
import pytest

from server.replay.manager import ReplayManager
from server.replay.timeline import FlightTimeline
from shared.timeutil import NS_PER_S
from shared.topics import TOPIC_TAM_POSE
from shared.tum import format_tum, parse_tum
from tests.server.replay.flightlog import START_NS, T_odom_base_at, WrittenFlight, write_flight

DURATION_S = 8.0
REFINED_FROM_NS = START_NS + 2 * NS_PER_S
REFINED_TO_NS = START_NS + 5 * NS_PER_S
SHIFT_M = np.array([0.4, -0.2, 0.1])


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> WrittenFlight:
    return write_flight(tmp_path_factory.mktemp("flights") / "f1.mcap", DURATION_S)


def refined_trajectory(shift_m: np.ndarray = SHIFT_M) -> tuple[np.ndarray, np.ndarray]:
    """The flight's poses moved by ``shift_m``, at 100 Hz over 2–5 s: a refine of part of it."""
    stamps = np.arange(REFINED_FROM_NS, REFINED_TO_NS + 1, NS_PER_S // 100, dtype=np.int64)
    T = np.array([T_odom_base_at(int(t)) for t in stamps])
    T[:, :3, 3] += shift_m
    return stamps, T


def test_poses_inside_the_refined_span_are_the_refined_ones(flight: WrittenFlight) -> None:
    streamed = FlightTimeline(flight.path)
    refined = FlightTimeline(flight.path, refined=refined_trajectory())
    try:
        stamps = refined.pose.stamp_ns
        inside = (stamps >= REFINED_FROM_NS) & (stamps <= REFINED_TO_NS)
        assert 0 < refined.refined_poses == int(inside.sum()) < len(stamps)
        assert streamed.refined_poses == 0
        moved = refined.pose.position_odom - streamed.pose.position_odom
        np.testing.assert_allclose(
            moved[inside], np.broadcast_to(SHIFT_M, moved[inside].shape), atol=1e-9
        )
        np.testing.assert_array_equal(moved[~inside], 0.0)
        np.testing.assert_allclose(
            np.abs(np.sum(refined.pose.q_xyzw * streamed.pose.q_xyzw, axis=1)), 1.0, atol=1e-9
        )
        np.testing.assert_array_equal(refined.pose.log_ns, streamed.pose.log_ns)
        # the trail a seek draws is the refined one
        t_end = int(refined.pose.log_ns[-1])
        trail = refined.pose.kept_until(t_end)
        assert np.isclose(
            trail, refined.pose.position_odom[refined.pose.kept].astype(np.float32)
        ).all()
    finally:
        streamed.close()
        refined.close()


def test_playback_pose_messages_carry_the_refined_pose(flight: WrittenFlight) -> None:
    timeline = FlightTimeline(flight.path, refined=refined_trajectory())
    try:
        found = list(timeline.messages(timeline.start_ns - 1, timeline.end_ns, (TOPIC_TAM_POSE,)))
        assert len(found) == len(timeline.pose)
        shifted = 0
        for _, _, msg in found:
            stamp = msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec
            p = msg.pose.pose.position
            expected = T_odom_base_at(stamp)[:3, 3]
            if REFINED_FROM_NS <= stamp <= REFINED_TO_NS:
                expected = expected + SHIFT_M
                shifted += 1
            np.testing.assert_allclose([p.x, p.y, p.z], expected, atol=1e-9)
        assert shifted == timeline.refined_poses
    finally:
        timeline.close()


class RefinedFiles:
    """The flight library's two refine look-ups, over a TUM file as the library keeps it."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def reprocessed_version(self, flight_id: str) -> tuple[int, int] | None:
        if not self.path.is_file():
            return None
        stat = self.path.stat()
        return stat.st_size, stat.st_mtime_ns

    def reprocessed_poses(self, flight_id: str) -> tuple[np.ndarray, np.ndarray] | None:
        return parse_tum(self.path.read_text()) if self.path.is_file() else None


def test_a_new_refine_opens_a_new_timeline(flight: WrittenFlight, tmp_path: Path) -> None:
    tum = tmp_path / "f1.processed.tum"
    manager = ReplayManager(lambda flight_id: flight.path, refined=RefinedFiles(tum))

    async def replay_pose_at(t_ns: int) -> tuple[np.ndarray, str]:
        """Opens a session (left open: its timeline stays cached) and reads its pose."""
        session = await manager.open("f1")
        i = session.timeline.pose.index_at(t_ns)
        kind = "refined" if session.timeline.refined_poses else "streamed"
        return session.timeline.pose.position_odom[i].copy(), kind

    async def scenario() -> None:
        t_ns = REFINED_FROM_NS + NS_PER_S  # a log time inside the refined span
        try:
            before, kind = await replay_pose_at(t_ns)
            assert kind == "streamed"
            tum.write_text(format_tum(*refined_trajectory()))
            first, kind = await replay_pose_at(t_ns)
            assert kind == "refined"
            np.testing.assert_allclose(first - before, SHIFT_M, atol=1e-9)
            tum.write_text(format_tum(*refined_trajectory(2 * SHIFT_M)))
            os.utime(tum, ns=(tum.stat().st_atime_ns, tum.stat().st_mtime_ns + 1_000_000))
            second, _ = await replay_pose_at(t_ns)
            np.testing.assert_allclose(second - before, 2 * SHIFT_M, atol=1e-9)
            again, _ = await replay_pose_at(t_ns)  # same file, same refine: the cached timeline
            np.testing.assert_array_equal(again, second)
            timelines = {id(s.timeline) for s in manager.sessions}
            assert len(timelines) == 3
        finally:
            await manager.close_all()

    asyncio.run(scenario())


def test_a_refine_that_does_not_cover_the_flight_changes_nothing(flight: WrittenFlight) -> None:
    stamps, T = refined_trajectory()
    later = (stamps + 3600 * NS_PER_S, T)
    timeline = FlightTimeline(flight.path, refined=later)
    streamed = FlightTimeline(flight.path)
    try:
        assert timeline.refined_poses == 0
        np.testing.assert_array_equal(timeline.pose.position_odom, streamed.pose.position_odom)
    finally:
        timeline.close()
        streamed.close()
