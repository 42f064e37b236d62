"""The motion method's statistics, on the simulator's flight controller with a stand-in LiDAR
(the truth plus pose noise; no odometry run): its σ stays honest whatever the FC's bias, and it
follows the FC the drone has, not the one the prior assumed."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from agent.calibration import FcBiasPrior
from agent.calibration.hand_eye import RotationFit, fit_rotation
from agent.sim.flight_controller import FcNoise
from tests.agent.calibration.fc_flights import flight_windows

SEEDS = (11, 12, 13, 14)
DURATION_S = {"orbit": 60.0, "calibration": 72.0}
EPSILON_RAD = math.radians(0.3)
NOMINAL = FcNoise()
SIM_PRIOR = FcBiasPrior(NOMINAL.velocity_bias_m_s, NOMINAL.velocity_bias_time_constant_s)
"""A prior centred on the simulator's nominal FC: what a profile that calls a worse FC nominal
passes (the reviewer's 7σ case)."""


@functools.cache
def _fit(scenario: str, seed: int, bias_scale: float, nominal_prior: bool) -> RotationFit:
    windows = flight_windows(scenario, seed, DURATION_S[scenario], bias_scale, EPSILON_RAD)
    return fit_rotation(windows, SIM_PRIOR if nominal_prior else FcBiasPrior())


@pytest.mark.parametrize("scenario", ["orbit", "calibration"])
@pytest.mark.parametrize("bias_scale", [0.25, 1.0, 4.0])
def test_the_error_stays_within_three_sigma_whatever_the_fc_bias(
    scenario: str, bias_scale: float
) -> None:
    """With the default broad prior, and with one centred on the nominal FC when the FC is
    4× worse than that."""
    for seed in SEEDS:
        for nominal_prior in (False, True) if bias_scale == 4.0 else (False,):
            fit = _fit(scenario, seed, bias_scale, nominal_prior)
            z = (fit.epsilon_rad - EPSILON_RAD) / fit.sigma_rad
            assert abs(z) <= 3.0, (seed, nominal_prior, math.degrees(fit.epsilon_rad), fit)


def test_sigma_follows_the_fc_the_drone_has_not_the_prior() -> None:
    """An orbit keeps one body-frame direction of travel, where a bias and a zero-angle error
    look alike: with an FC 4× worse than the prior says, σ grows with it (the data measure the
    bias), and the measured bias level is the FC's."""
    sigma = {}
    for scale, nominal_prior in ((1.0, False), (4.0, True)):
        fits = [_fit("orbit", seed, scale, nominal_prior) for seed in SEEDS]
        sigma[scale] = float(np.median([f.sigma_rad for f in fits]))
        level = float(np.median([f.bias_sigma_m_s for f in fits]))
        assert level == pytest.approx(scale * NOMINAL.velocity_bias_m_s, rel=0.4)
    assert sigma[4.0] > 2.5 * sigma[1.0]


def test_the_manoeuvre_separates_the_zero_angle_from_the_bias() -> None:
    """With an FC 4× the simulator's, an orbit leaves σ at tenths of a degree; the calibration
    manoeuvre's brisk reversals bring 2σ under 0.1°."""
    for seed in SEEDS:
        assert _fit("orbit", seed, 4.0, False).sigma_rad > math.radians(0.2)
        assert 2.0 * _fit("calibration", seed, 4.0, False).sigma_rad <= math.radians(0.1)
