"""The motion method through the real odometry on simulated flights with an FC 4× the
simulator's default: the calibration manoeuvre lands within 0.1° at 2σ ≤ 0.1°, and an orbit's σ
stays honest when the prior believes the FC is nominal (where a fixed prior gave 7σ)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from agent.calibration import FcBiasPrior, estimate_zero_angle, manoeuvre_progress
from agent.offline.log_data import load_raw_log
from agent.sim.flight_controller import FcNoise
from agent.sim.runner import write_sim_log

TRUE_RAD = 0.3
BIAS_SCALE = 4.0
NOMINAL = FcNoise()
WORSE = FcBiasPrior(NOMINAL.velocity_bias_m_s * BIAS_SCALE, NOMINAL.velocity_bias_time_constant_s)
"""A profile that knows its FC is this bad."""
BELIEVED_NOMINAL = FcBiasPrior(NOMINAL.velocity_bias_m_s, NOMINAL.velocity_bias_time_constant_s)
"""A profile that calls it nominal."""


def _log(folder: Path, scenario: str, duration_s: float, seed: int, off_deg: float) -> Path:
    out = folder / f"{scenario}.mcap"
    write_sim_log(scenario, duration_s, seed, out, progress=False, zero_angle_true_rad=TRUE_RAD,
                  zero_angle_recorded_rad=TRUE_RAD + math.radians(off_deg),
                  fc_velocity_bias_scale=BIAS_SCALE)  # fmt: skip
    return out


@pytest.fixture(scope="module")
def manoeuvre_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _log(tmp_path_factory.mktemp("flights"), "calibration", 72.0, 7, -2.0)


@pytest.fixture(scope="module")
def orbit_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _log(tmp_path_factory.mktemp("flights"), "orbit", 45.0, 8, 3.0)


def test_the_manoeuvre_lands_within_a_tenth_of_a_degree(manoeuvre_log: Path) -> None:
    data = load_raw_log(manoeuvre_log)
    est = estimate_zero_angle(data, "motion")
    error = est.zero_angle_rad - TRUE_RAD
    assert abs(error) <= math.radians(0.1)
    assert 2.0 * est.sigma_rad <= math.radians(0.1)
    assert abs(error) <= 3.0 * est.sigma_rad
    # The live progress bar's prediction from the FC's poses alone said as much.
    progress = manoeuvre_progress(data.ro, fc_prior=WORSE, T_base_mount=data.T_base_mount)
    assert progress.done
    assert progress.predicted_sigma_rad == pytest.approx(est.sigma_rad, rel=0.35)


def test_an_orbit_is_honest_about_a_worse_fc_than_its_profile_says(orbit_log: Path) -> None:
    est = estimate_zero_angle(load_raw_log(orbit_log), "motion", fc_prior=BELIEVED_NOMINAL)
    assert abs(est.zero_angle_rad - TRUE_RAD) <= 3.0 * est.sigma_rad
    assert est.sigma_rad > math.radians(0.2)  # an orbit cannot tell this FC's bias apart
