"""The agent's zero angle: persisted across restarts, validated, applied live to the sweeps,
recorded in the onboard raw log, previewed and estimated on command."""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

from agent.calibration.wall import fit_wall
from agent.lidar.geometry import beam_angles_rad, points_base
from agent.live.calibration import AgentCalibration, preview_json
from agent.live.commands import CommandError
from agent.live.pipeline import LivePipeline, SweepSnapshot
from agent.live.recorder import OnboardRecorder
from agent.odometry.config import TamConfig
from agent.rawlog import RawLogReader
from agent.sim.runner import event_message, scenario_by_name
from agent.sim.simulator import HangarSimulator
from shared import conversions as conv
from shared.topics import TOPIC_TF_STATIC

ZERO_RAD = 0.0375
WAIT_S = 60.0
SQUARE_STATIC = dataclasses.replace(scenario_by_name("static"), heading_sigma_rad=0.0)
"""The hover exactly square to the wall: these tests check how a zero angle is applied, not
how square a pilot holds the nose."""


def _set(cal: AgentCalibration, **body: object) -> dict[str, object]:
    reply: dict[str, object] = json.loads(cal.handle_calibration(json.dumps(body).encode()))
    return reply


def test_a_restarted_agent_keeps_the_applied_value(tmp_path: Path) -> None:
    file = tmp_path / "cfg" / "d1.calibration.json"
    cal = AgentCalibration("d1", ZERO_RAD, "simulator", file)
    assert json.loads(cal.handle_calibration(None))["zero_angle_rad"] == ZERO_RAD
    reply = _set(cal, zero_angle_rad=0.05, method="wall", by="tester")
    assert reply["zero_angle_rad"] == 0.05 and reply["source"] == "wall"
    again = AgentCalibration("d1", ZERO_RAD, "simulator", file)
    assert again.zero_angle_rad == 0.05
    (change,) = json.loads(again.handle_calibration(None))["history"]
    assert change["old_zero_angle_rad"] == ZERO_RAD and change["by"] == "tester"
    assert not list(file.parent.glob("*.tmp"))  # the atomic write left no temporary


def test_a_corrupt_file_falls_back_to_the_source(tmp_path: Path) -> None:
    file = tmp_path / "d1.calibration.json"
    file.write_text('{"zero_angle_rad": 9.0}')
    assert AgentCalibration("d1", ZERO_RAD, "simulator", file).zero_angle_rad == ZERO_RAD
    file.write_text("{not json")
    assert AgentCalibration("d1", ZERO_RAD, "simulator", file).zero_angle_rad == ZERO_RAD


@pytest.mark.parametrize(
    "body",
    [
        {"zero_angle_rad": math.pi + 1e-6},
        {"zero_angle_rad": -math.pi},
        {"zero_angle_rad": "0.1"},
        {"zero_angle_rad": None},
        {"zero_angle_rad": 0.1, "by": ""},
        {"zero_angle_rad": 0.1, "expected_zero_angle_rad": "x"},
    ],
)
def test_bad_values_are_refused_and_nothing_changes(
    tmp_path: Path, body: dict[str, object]
) -> None:
    cal = AgentCalibration("d1", ZERO_RAD, "simulator", tmp_path / "c.json")
    with pytest.raises(CommandError, match=r"^invalid: "):
        _set(cal, **body)
    assert cal.zero_angle_rad == ZERO_RAD
    assert not (tmp_path / "c.json").exists()


def test_a_stale_expected_value_is_a_conflict(tmp_path: Path) -> None:
    cal = AgentCalibration("d1", ZERO_RAD, "simulator", None)
    _set(cal, zero_angle_rad=0.04, expected_zero_angle_rad=ZERO_RAD)
    with pytest.raises(CommandError, match=r"^conflict: .*0\.04"):
        _set(cal, zero_angle_rad=0.06, expected_zero_angle_rad=ZERO_RAD)
    assert cal.zero_angle_rad == 0.04


def test_a_change_is_recorded_in_the_onboard_raw_log(tmp_path: Path) -> None:
    recorder = OnboardRecorder(tmp_path, "d1", zero_angle_rad=ZERO_RAD, calibration_source="sim")
    recorder.start()
    cal = AgentCalibration("d1", ZERO_RAD, "sim", None)
    cal.attach(LivePipeline(TamConfig(), ZERO_RAD), recorder)
    _set(cal, zero_angle_rad=-0.2, method="manual", by="operator@127.0.0.1")
    recorder.close()
    meta = RawLogReader(recorder.path).metadata()
    change = meta["calibration_change"]
    assert float(change["old_zero_angle_rad"]) == ZERO_RAD
    assert float(change["zero_angle_rad"]) == -0.2
    assert change["by"] == "operator@127.0.0.1" and change["method"] == "manual"
    assert int(change["changed_ns"]) > 0
    assert float(meta["calibration"]["zero_angle_rad"]) == ZERO_RAD  # the run started with it


def _wait_sweep(pipeline: LivePipeline, zero_rad: float) -> SweepSnapshot:
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        snap = pipeline.latest_sweep
        if snap is not None and snap.zero_angle_rad == zero_rad:
            return snap
        time.sleep(0.05)
    raise AssertionError(f"no sweep with zero angle {zero_rad}")


def _wall_yaw(snap: SweepSnapshot) -> float:
    alpha = beam_angles_rad(snap.ranges_m.shape[1])
    valid = np.isfinite(snap.ranges_m)
    p = points_base(np.where(valid, snap.ranges_m, 0.0), alpha, snap.theta_rad, snap.T_base_mount)
    fit = fit_wall(p[valid], np.random.default_rng(0))
    assert fit is not None
    return fit.yaw_rad


def test_a_new_zero_angle_turns_every_sweep_from_then_on(tmp_path: Path) -> None:
    """Applied live: the wall the drone faces turns by −Δ in the sweeps registered after it."""
    sim = HangarSimulator(SQUARE_STATIC, seed=2)
    true_rad = sim.true_zero_angle_rad
    pipeline = LivePipeline(TamConfig(), true_rad)
    cal = AgentCalibration("d1", true_rad, "simulator", tmp_path / "c.json")
    cal.attach(pipeline, None)
    pipeline.start()
    try:
        pipeline.feed(TOPIC_TF_STATIC, conv.tf_static_msg(sim.start_ns, sim.T_base_laser_mount))
        events = sim.events(6.0)
        for event in events:
            pipeline.feed(*event_message(event))
            if sim.to_s(event.stamp_ns) > 3.0:
                break
        before = _wait_sweep(pipeline, true_rad)
        delta = math.radians(4.0)
        _set(cal, zero_angle_rad=true_rad + delta)
        for event in events:
            pipeline.feed(*event_message(event))
        after = _wait_sweep(pipeline, true_rad + delta)
    finally:
        pipeline.stop()
    assert abs(_wall_yaw(before)) < math.radians(0.1)
    assert _wall_yaw(after) == pytest.approx(-delta, abs=math.radians(0.1))
    # The preview hands the page raw encoder angles, independent of the zero angle in force.
    preview = preview_json(after, cal.zero_angle_rad)
    encoder = np.asarray(preview["encoder_rad"]).reshape(preview["scans"], preview["beams"])
    expected = np.mod(after.theta_rad[:, ::3] - (true_rad + delta), 2 * np.pi)
    assert np.allclose(encoder, expected, atol=1e-6)
    assert preview["zero_angle_rad"] == true_rad + delta


def test_estimate_command_runs_over_the_last_seconds(tmp_path: Path) -> None:
    sim = HangarSimulator(SQUARE_STATIC, seed=6)
    cal = AgentCalibration("d1", 0.0, "configuration", None)  # 2.15° off the sim's truth
    cal.ring.add(TOPIC_TF_STATIC, conv.tf_static_msg(sim.start_ns, sim.T_base_laser_mount))
    for event in sim.events(8.0):
        cal.ring.add(*event_message(event))
    with pytest.raises(CommandError, match=r"^invalid: "):
        cal.handle_estimate(b'{"method": "guess"}')
    with pytest.raises(CommandError, match=r"^invalid: "):
        cal.handle_estimate(b'{"seconds": 1000}')
    job = json.loads(cal.handle_estimate(b'{"method": "wall", "seconds": 6}'))
    deadline = time.monotonic() + WAIT_S
    while job["state"] == "running" and time.monotonic() < deadline:
        time.sleep(0.1)
        job = json.loads(cal.handle_estimate(None))
    assert job["state"] == "done", job
    assert abs(job["result"]["zero_angle_rad"] - sim.true_zero_angle_rad) < math.radians(0.1)
    assert cal.zero_angle_rad == 0.0  # an estimate is not applied by itself
