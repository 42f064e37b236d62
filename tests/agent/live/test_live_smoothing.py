"""A live flight's re-solves (``mapping.live_smoothing_sweeps``) through the live pipeline: the
forward pass and ``/tam/pose`` are what they are without them; the re-solved intervals come as
extra ``/tam/path`` messages that move the poses the ground station tags with."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from agent.live.log_replay import FED_TOPICS, replay_log
from agent.live.pipeline import POSE_RATE_SWEEPS, LivePipeline, PoseEstimate, RefinedPath
from agent.odometry.config import TamConfig
from agent.odometry.tracker import LidarOdometry
from agent.rawlog import RawLogReader
from agent.sim.runner import write_sim_log
from server.flights.trajectory import merge_refined
from shared import msgs, se3
from shared.timeutil import NS_PER_S

DURATION_S = 24.0
EVERY = 5
OFF = TamConfig.model_validate({"mapping": {"live_smoothing_sweeps": 0}})
ON = TamConfig.model_validate({"mapping": {"live_smoothing_sweeps": EVERY}})


@dataclass
class Published:
    poses: list[PoseEstimate] = field(default_factory=list)
    paths: list[tuple[int, RefinedPath]] = field(default_factory=list)
    pipeline: LivePipeline | None = None


def _replay(log: Path, config: TamConfig) -> Published:
    out = Published()
    out.pipeline = replay_log(log, config, out.poses.append, lambda t, p: out.paths.append((t, p)))
    return out


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("live-smoothing") / "orbit-4.mcap"
    write_sim_log("orbit", DURATION_S, 4, path, progress=False)
    return path


@pytest.fixture(scope="module")
def flights(log: Path) -> tuple[Published, Published]:
    return _replay(log, OFF), _replay(log, ON)


def _same_path(a: RefinedPath, b: RefinedPath) -> bool:
    return bool(
        np.array_equal(a.stamps_ns, b.stamps_ns) and np.array_equal(a.T_odom_base, b.T_odom_base)
    )


def _spans(published: Published) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(p.stamps_ns, p.T_odom_base) for _, p in published.paths]


def test_the_forward_pass_and_tam_pose_are_untouched(
    flights: tuple[Published, Published],
) -> None:
    off, on = flights
    assert len(on.poses) == len(off.poses) > 1000
    for a, b in zip(off.poses, on.poses, strict=True):
        assert a.stamp_ns == b.stamp_ns
        np.testing.assert_array_equal(a.T_odom_base, b.T_odom_base)
    # every forward path comes, in order and unchanged, among the smoothed flight's paths
    extra, k = [], 0
    for _, path in on.paths:
        if k < len(off.paths) and _same_path(path, off.paths[k][1]):
            k += 1
        else:
            extra.append(path)
    assert k == len(off.paths)
    assert on.pipeline is not None and off.pipeline is not None
    assert off.pipeline.smoothing_runs == 0 and off.pipeline.smoothing_republished == 0
    assert on.pipeline.smoothing_runs >= (on.pipeline.sweeps_processed - 4) // EVERY
    assert len(extra) == on.pipeline.smoothing_republished > 0
    assert 0.0 < on.pipeline.last_smoothing_ms < 1000.0


def test_re_solved_paths_move_poses_over_published_intervals(
    flights: tuple[Published, Published],
) -> None:
    """Each extra path spans whole intervals already published (from a knot to a knot), and
    merged as the ground station merges them it moves the tagging poses."""
    off, on = flights
    knots = {int(p.stamps_ns[0]) for _, p in off.paths} | {
        int(p.stamps_ns[-1]) for _, p in off.paths
    }
    forward_stamps = np.unique(np.concatenate([p.stamps_ns for _, p in off.paths]))
    extra = [p for _, p in on.paths if not any(_same_path(p, q) for _, q in off.paths)]
    assert extra
    for path in extra:
        assert int(path.stamps_ns[0]) in knots and int(path.stamps_ns[-1]) in knots
        assert np.all(np.diff(path.stamps_ns) > 0)
        assert np.isin(path.stamps_ns, forward_stamps).all()
    stream_t = np.array([p.stamp_ns for p in off.poses], dtype=np.int64)
    stream_T = np.stack([p.T_odom_base for p in off.poses])
    t_off, T_off = merge_refined(
        stream_t, stream_T, [(p.stamps_ns, p.T_odom_base) for _, p in off.paths]
    )
    t_on, T_on = merge_refined(
        stream_t, stream_T, [(p.stamps_ns, p.T_odom_base) for _, p in on.paths]
    )
    np.testing.assert_array_equal(t_on, t_off)
    moved_m = np.linalg.norm(se3.relative(T_off, T_on)[:, :3, 3], axis=1)
    assert 1e-4 < moved_m.max() < 0.1


def test_the_end_of_the_log_settles_its_last_sweeps(
    flights: tuple[Published, Published],
) -> None:
    """The last sweeps after the last periodic re-solve are re-solved once at the end (in a
    flight: when the agent stops), so the newest knot is re-solved too; settling again, with no
    new sweep, changes nothing."""
    off, on = flights
    assert on.pipeline is not None
    assert on.pipeline.sweeps_processed % EVERY != 0  # else this log would not test the end
    assert on.pipeline.smoothing_runs == -(-on.pipeline.sweeps_processed // EVERY)
    last_knot = max(int(p.stamps_ns[-1]) for _, p in off.paths)
    extra = [p for _, p in on.paths if not any(_same_path(p, q) for _, q in off.paths)]
    assert max(int(p.stamps_ns[-1]) for p in extra) == last_knot
    runs, sent = on.pipeline.smoothing_runs, len(on.paths)
    on.pipeline.settle()
    assert (on.pipeline.smoothing_runs, len(on.paths)) == (runs, sent)


def test_a_failing_re_solve_costs_only_its_updates(
    log: Path, flights: tuple[Published, Published], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A re-solve that raises is counted and logged; the flight's poses and forward paths go on
    exactly as without re-solves."""

    def broken(self: LidarOdometry) -> None:
        raise np.linalg.LinAlgError("singular")

    monkeypatch.setattr(LidarOdometry, "smooth_recent", broken)
    off, _ = flights
    failing = _replay(log, ON)
    assert failing.pipeline is not None and failing.pipeline.smoothing_runs == 0
    runs = -(-failing.pipeline.sweeps_processed // EVERY)  # every EVERY sweeps, and the end's
    assert failing.pipeline.worker_errors == runs
    assert len(failing.paths) == len(off.paths)
    assert all(_same_path(a, b) for (_, a), (_, b) in zip(failing.paths, off.paths, strict=True))
    assert len(failing.poses) == len(off.poses)


def test_tam_pose_carries_the_latest_correction_on_at_the_last_sweeps_mean_rate(
    flights: tuple[Published, Published],
) -> None:
    """Past the latest sweep's end ``/tam/pose`` moves, on top of RO, at the mean translation
    rate of the last ``POSE_RATE_SWEEPS`` corrections, not at the latest one's alone (which also
    holds whatever jump that sweep made)."""
    pipeline = flights[1].pipeline  # re-solving: the odometry keeps every correction
    assert pipeline is not None
    recent = list(pipeline._odometry.corrections)[-POSE_RATE_SWEEPS:]
    mean_rate = np.mean([c.translation_rate_m_per_ns for c in recent], axis=0)
    own_rate = recent[-1].translation_rate_m_per_ns
    half_s = NS_PER_S // 2
    assert np.linalg.norm(own_rate - mean_rate) * half_s > 1e-4  # the two differ here
    end_ns = recent[-1].t1_ns + (recent[-1].t1_ns - recent[-1].t0_ns) // 2
    T_ro = se3.from_rotvec_translation([0.0, 0.0, 0.3], [4.0, -2.0, 5.0])
    a, b = (pipeline.corrected(end_ns + k * half_s, T_ro, msgs.Twist()).T_odom_base for k in (1, 2))
    np.testing.assert_allclose(a[:3, :3], b[:3, :3], atol=1e-15)  # the rotation held
    np.testing.assert_allclose(b[:3, 3] - a[:3, 3], mean_rate * half_s, atol=1e-9)


def test_stopping_the_live_worker_settles_its_last_sweeps(log: Path) -> None:
    """The agent's worker thread, fed the log as a flight feeds it: stopping it re-solves the
    sweeps that came after its last periodic re-solve (here, with re-solves every 1000 sweeps,
    all of them)."""
    reader = RawLogReader(log)
    rare = TamConfig.model_validate({"mapping": {"live_smoothing_sweeps": 1000}})
    pipeline = LivePipeline(rare, reader.zero_angle_rad() or 0.0, queue_size=0)
    pipeline.start()
    present = [t for t in FED_TOPICS if t in reader.topics()]
    for topic, _, msg in reader.messages(present):
        pipeline.feed(topic, msg)
    deadline = time.monotonic() + 120.0
    seen, quiet_since = -1, time.monotonic()
    while time.monotonic() - quiet_since < 3.0 and time.monotonic() < deadline:
        if pipeline.sweeps_processed != seen:  # still working through the log
            seen, quiet_since = pipeline.sweeps_processed, time.monotonic()
        time.sleep(0.05)
    assert pipeline.sweeps_processed > 10 and pipeline.smoothing_runs == 0
    pipeline.stop(timeout_s=30.0)
    assert pipeline.smoothing_runs == 1 and pipeline.smoothing_republished > 0
    pipeline.stop()  # nothing new to settle
    assert pipeline.smoothing_runs == 1
