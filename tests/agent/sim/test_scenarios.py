"""Scenario trajectories: clear of geometry, flyable by a quadrotor, looping, seeded."""

from __future__ import annotations

import numpy as np
import pytest

from agent.sim.hangar import build_hangar_world
from agent.sim.scenarios import SCENARIOS

CLEARANCE_M = 1.0
MAX_ACCEL_M_S2 = 3.5
MAX_YAW_RATE_RAD_S = np.deg2rad(60.0)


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
    assert accel.max() <= MAX_ACCEL_M_S2
    # Tilt ≈ a/g: the body z axis leans by atan(a_horizontal / g).
    tilt = np.arccos(np.clip(state.R_odom_base[:, 2, 2], -1.0, 1.0))
    expected = np.arctan2(
        np.linalg.norm(state.acceleration[:, :2], axis=1), 9.80665 + state.acceleration[:, 2]
    )
    np.testing.assert_allclose(tilt, expected, atol=1e-6)
    if name != "sprint":
        assert np.abs(trajectory.yaw_rate(times)).max() <= MAX_YAW_RATE_RAD_S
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
    assert {"orbit", "close-pass", "static", "sprint"} <= set(SCENARIOS)
    for name, scenario in SCENARIOS.items():
        assert scenario.name == name and len(scenario.description) > 20
        assert 0.01 < abs(scenario.zero_angle_rad) < 0.2
