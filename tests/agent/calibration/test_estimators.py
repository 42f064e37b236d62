"""Zero-angle estimators against the simulator's truth, and their refusals."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agent.calibration import Unobservable, estimate_zero_angle, wrap_angle
from agent.calibration.buffer import RawRing
from agent.calibration.wall import NOSE_SQUARE_SIGMA_RAD
from agent.offline.log_data import load_raw_log
from agent.sim.runner import event_message, scenario_by_name, with_zero_angle, write_sim_log
from agent.sim.scenarios import SCENARIOS
from agent.sim.simulator import HangarSimulator
from shared import conversions as conv
from shared.topics import TOPIC_TF_STATIC
from tests.agent.calibration.conftest import ORBIT_TRUE_RAD, RECORDED_RAD, STATIC_TRUE_RAD

TARGET_RAD = math.radians(0.1)


def test_wall_fit_lands_within_a_tenth_of_a_degree_on_a_square_hover(
    square_static_log: Path,
) -> None:
    """The wall fit itself: an exactly square hover (a jig), squareness σ 0."""
    data = load_raw_log(square_static_log)
    assert data.zero_angle_rad == RECORDED_RAD  # starts 5° off
    est = estimate_zero_angle(data, "wall", nose_square_sigma_rad=0.0)
    assert est.method == "wall"
    assert abs(est.zero_angle_rad - STATIC_TRUE_RAD) < TARGET_RAD
    assert 0 < est.sigma_rad < TARGET_RAD
    assert est.samples >= 10
    assert data.scans[0].stamp_ns <= est.span_start_ns < est.span_end_ns


@pytest.mark.parametrize("seed", [0, 4, 5])
def test_the_wall_sigma_says_how_square_a_pilot_holds_the_nose(seed: int, tmp_path: Path) -> None:
    """The hover as flown (nose within ~1° of square, seeded): the error is the nose's and σ
    covers it; the method cannot promise a tenth of a degree."""
    out = tmp_path / "static.mcap"
    write_sim_log("static", 6.0, seed, out, progress=False, zero_angle_true_rad=STATIC_TRUE_RAD,
                  zero_angle_recorded_rad=RECORDED_RAD)  # fmt: skip
    est = estimate_zero_angle(load_raw_log(out), "wall")
    error = est.zero_angle_rad - STATIC_TRUE_RAD
    assert est.sigma_rad == pytest.approx(NOSE_SQUARE_SIGMA_RAD, rel=0.05)
    assert abs(error) <= 3.0 * est.sigma_rad
    nose_rad = SCENARIOS["static"].heading_error_rad(seed)
    assert error == pytest.approx(-nose_rad, abs=TARGET_RAD)  # the nose's error, read as zero angle


def test_auto_on_a_flight_picks_motion_and_lands_near_truth(orbit_log: Path) -> None:
    """30 s of orbit from a 14.5° wrong start: within 0.5° (the 0.1° target needs the
    3-minute flights of bench/calibration.py, where the FC's velocity bias averages out)."""
    est = estimate_zero_angle(load_raw_log(orbit_log), "auto")
    assert est.method == "motion"
    assert abs(est.zero_angle_rad - ORBIT_TRUE_RAD) < math.radians(0.5)
    assert abs(est.zero_angle_rad - ORBIT_TRUE_RAD) < 4 * est.sigma_rad
    assert est.sigma_rad < math.radians(0.5)


def test_auto_standing_still_picks_wall(static_log: Path) -> None:
    assert estimate_zero_angle(load_raw_log(static_log), "auto").method == "wall"


def test_motion_refuses_a_hover(static_log: Path) -> None:
    with pytest.raises(Unobservable, match="hovering"):
        estimate_zero_angle(load_raw_log(static_log), "motion")


def test_wall_refuses_a_flight(orbit_log: Path) -> None:
    with pytest.raises(Unobservable, match="standing still"):
        estimate_zero_angle(load_raw_log(orbit_log), "wall")


def _static_ring(flown_s: float, keep_s: float) -> RawRing:
    """The agent's ring after ``flown_s`` of the static hover (zero angle STATIC_TRUE_RAD)."""
    scenario = with_zero_angle(scenario_by_name("static"), STATIC_TRUE_RAD)
    sim = HangarSimulator(dataclasses.replace(scenario, heading_sigma_rad=0.0), seed=5)
    ring = RawRing(keep_s=keep_s)
    ring.add(TOPIC_TF_STATIC, conv.tf_static_msg(sim.start_ns, sim.T_base_laser_mount))
    for event in sim.events(flown_s):
        ring.add(*event_message(event))
    return ring


def test_live_ring_gives_the_same_answer_as_the_file() -> None:
    """The agent's ring of raw messages feeds the estimators like a recorded log."""
    data = _static_ring(10.0, keep_s=8.0).data(6.0, RECORDED_RAD)
    assert 5.5 < data.duration_s <= 6.0
    est = estimate_zero_angle(data, "wall", nose_square_sigma_rad=0.0)
    assert abs(est.zero_angle_rad - STATIC_TRUE_RAD) < TARGET_RAD


def test_a_young_ring_says_it_has_too_few_sweeps() -> None:
    """Asked for 8 s by an agent up for 1.6 s (one complete sweep), the wall method says so."""
    ring = _static_ring(1.6, keep_s=60.0)
    with pytest.raises(Unobservable, match="only 1 complete sweep in the data"):
        estimate_zero_angle(ring.data(8.0, RECORDED_RAD), "wall")


@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_angle_is_in_half_open_range_and_equivalent(angle: float) -> None:
    w = wrap_angle(angle)
    assert -math.pi < w <= math.pi
    assert math.isclose(math.cos(w), math.cos(angle), abs_tol=1e-9)
    assert math.isclose(math.sin(w), math.sin(angle), abs_tol=1e-9)
    assert wrap_angle(-math.pi) == math.pi
    assert np.isfinite(w)
