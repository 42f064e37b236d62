"""Scenario trajectories: clear of geometry, flyable by a quadrotor, looping, seeded."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agent.sim.hangar import build_hangar_world
from agent.sim.scenarios import SCENARIOS

CLEARANCE_M = 1.0
MAX_ACCEL_M_S2 = 3.5
MAX_YAW_RATE_RAD_S = np.deg2rad(60.0)
BRISK = {"sprint", "calibration"}
"""Scenarios flown hard on purpose (fast dashes; the calibration manoeuvre's reversals)."""
BRISK_MAX_ACCEL_M_S2 = 5.0
"""ArduPilot Loiter's default acceleration limit."""
BRISK_MAX_TILT_DEG = 27.0


@pytest.mark.parametrize("name", sorted(SCENARIOS))
@pytest.mark.parametrize("seed", [0, 1, 7])
def test_truth_trajectory_keeps_clear_of_all_geometry(name: str, seed: int) -> None:
    trajectory = SCENARIOS[name].build_trajectory(seed)
    times = np.arange(0.0, trajectory.period_s * 1.5, 0.05)
    state = trajectory.state(times)
    dist = build_hangar_world().distance(state.position, times)
    assert dist.min() >= CLEARANCE_M, (name, seed, state.position[np.argmin(dist)])


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_motion_is_quadrotor_like(name: str) -> None:
    trajectory = SCENARIOS[name].build_trajectory(0)
    times = np.arange(0.0, trajectory.period_s, 0.02)
    state = trajectory.state(times)
    accel = np.linalg.norm(state.acceleration, axis=1)
    assert accel.max() <= (BRISK_MAX_ACCEL_M_S2 if name in BRISK else MAX_ACCEL_M_S2)
    # Tilt ≈ a/g: the body z axis leans by atan(a_horizontal / g).
    tilt = np.arccos(np.clip(state.R_odom_base[:, 2, 2], -1.0, 1.0))
    expected = np.arctan2(
        np.linalg.norm(state.acceleration[:, :2], axis=1), 9.80665 + state.acceleration[:, 2]
    )
    np.testing.assert_allclose(tilt, expected, atol=1e-6)
    assert np.rad2deg(tilt.max()) < BRISK_MAX_TILT_DEG
    if name != "sprint":
        assert np.abs(trajectory.yaw_rate(times)).max() <= MAX_YAW_RATE_RAD_S
    if name not in BRISK:
        assert np.rad2deg(tilt.max()) < 10.0


def test_orbit_flies_two_to_six_metres_from_the_aircraft_and_loops() -> None:
    trajectory = SCENARIOS["orbit"].build_trajectory(0)
    assert trajectory.period_s < SCENARIOS["orbit"].default_duration_s
    times = np.array([3.0, 3.0 + trajectory.period_s, 3.0 + 5 * trajectory.period_s])
    position, R = trajectory.poses(times)
    np.testing.assert_allclose(position[0], position[1], atol=1e-9)
    np.testing.assert_allclose(R[0], R[2], atol=1e-9)
    all_times = np.arange(0.0, trajectory.period_s, 0.5)
    pos = trajectory.poses(all_times)[0]
    dist = build_hangar_world().distance(pos, all_times)
    assert np.median(dist) > 2.0 and np.median(dist) < 6.0


def test_seed_changes_the_flight_reproducibly() -> None:
    build = SCENARIOS["orbit"].build_trajectory
    t = np.linspace(0.0, 50.0, 11)
    np.testing.assert_array_equal(build(3).poses(t)[0], build(3).poses(t)[0])
    assert np.abs(build(3).poses(t)[0] - build(4).poses(t)[0]).max() > 0.05


def test_scenarios_are_documented_and_have_a_nonzero_zero_angle() -> None:
    assert {"orbit", "close-pass", "static", "sprint", "calibration"} <= set(SCENARIOS)
    for name, scenario in SCENARIOS.items():
        assert scenario.name == name and len(scenario.description) > 20
        assert 0.01 < abs(scenario.zero_angle_rad) < 0.2


def _body_velocity(name: str, seed: int, step_s: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Times and the body-frame horizontal velocity (N, 2) over one loop of a scenario."""
    trajectory = SCENARIOS[name].trajectory(seed)
    times = np.arange(0.0, trajectory.period_s, step_s)
    state = trajectory.state(times)
    v_body = np.einsum("nji,nj->ni", state.R_odom_base, state.velocity)[:, :2]
    return times, v_body


def test_calibration_holds_the_heading_and_flies_along_then_across_the_nose() -> None:
    """What a pilot is told: ~70 s, heading held, legs reversing every ~2 s along the nose, then
    as many across it; and it loops (the live simulator flies it forever)."""
    for seed in (0, 3):
        trajectory = SCENARIOS["calibration"].trajectory(seed)
        assert 60.0 <= trajectory.period_s <= 75.0
        assert trajectory.period_s <= SCENARIOS["calibration"].default_duration_s
        times, v = _body_velocity("calibration", seed)
        assert np.abs(trajectory.yaw_rate(times)).max() < 1e-9
        first = times < 0.45 * trajectory.period_s  # the two diagonal moves left out
        second = (times > 0.52 * trajectory.period_s) & (times < 0.95 * trajectory.period_s)
        along, across = v[:, 0], v[:, 1]
        assert np.abs(along[first]).max() > 3.0 > np.abs(across[first]).max() * 5.0
        assert np.abs(across[second]).max() > 3.0 > np.abs(along[second]).max() * 5.0
        for component in (along[first], across[second]):
            moving = component[np.abs(component) > 0.5]
            reversals = int(np.sum(np.diff(np.sign(moving)) != 0))
            assert reversals >= 14
        p0, _ = trajectory.poses(np.array([1.0, 1.0 + trajectory.period_s]))
        np.testing.assert_allclose(p0[0], p0[1], atol=1e-9)


def test_the_static_hover_is_square_to_the_wall_only_as_a_pilot_holds_it() -> None:
    static = SCENARIOS["static"]
    errors = np.array([static.heading_error_rad(seed) for seed in range(200)])
    assert np.deg2rad(0.8) < errors.std() < np.deg2rad(1.2)
    assert static.heading_error_rad(4) == static.heading_error_rad(4)  # seeded
    yaw = static.trajectory(4).poses(np.array([5.0]))[1][0]
    assert np.arctan2(yaw[1, 0], yaw[0, 0]) == pytest.approx(-np.pi / 2 + errors[4], abs=1e-9)
    square = dataclasses.replace(static, heading_sigma_rad=0.0)
    yaw = square.trajectory(4).poses(np.array([5.0]))[1][0]
    assert np.arctan2(yaw[1, 0], yaw[0, 0]) == pytest.approx(-np.pi / 2, abs=1e-12)
    other = SCENARIOS["orbit"]
    assert other.heading_error_rad(4) == 0.0
