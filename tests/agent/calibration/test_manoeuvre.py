"""The calibration manoeuvre's progress from the FC's poses alone: legs counted as flown, the σ
it predicts tracks what the estimator gets, a hover shows no progress, bad input is refused."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from agent.calibration import (
    MANOEUVRE,
    CalibrationError,
    FcBiasPrior,
    ManoeuvreProgress,
    manoeuvre_progress,
)
from agent.calibration.hand_eye import ODOMETRY_ROTATION_SIGMA_RAD, fit_rotation
from agent.calibration.manoeuvre import LEGS_PER_DIRECTION, MAX_HISTORY_S
from agent.offline.log_data import PoseSeries
from agent.sim import scenarios
from agent.sim.flight_controller import FcNoise
from tests.agent.calibration.fc_flights import fc_flight, flight_windows

NOMINAL = FcNoise()


def _prior(bias_scale: float) -> FcBiasPrior:
    """What a profile that knows its FC says."""
    return FcBiasPrior(
        NOMINAL.velocity_bias_m_s * bias_scale, NOMINAL.velocity_bias_time_constant_s
    )


@functools.cache
def _fc(scenario: str, seed: int, duration_s: float) -> PoseSeries:
    return fc_flight(scenario, seed, duration_s, 1.0)[0]


def _upto(fc: PoseSeries, seconds: float) -> PoseSeries:
    keep = fc.stamps_ns <= fc.stamps_ns[0] + round(seconds * 1e9)
    return PoseSeries(fc.stamps_ns[keep], fc.T[keep])


def test_the_legs_are_counted_as_they_are_flown() -> None:
    fc = _fc("calibration", 3, 72.0)
    early = manoeuvre_progress(_upto(fc, 20.0), fc_prior=_prior(1.0))
    assert 8 <= early.along_legs <= 10 and early.across_legs == 0  # a leg every 2 s
    todo = f"fly {LEGS_PER_DIRECTION - early.along_legs} legs along the nose and 16 legs across it"
    assert early.message().endswith(todo)
    half = manoeuvre_progress(_upto(fc, 34.0), fc_prior=_prior(1.0))
    assert half.along_legs == LEGS_PER_DIRECTION and half.across_legs == 0
    assert half.across_missing == LEGS_PER_DIRECTION and not half.done
    assert half.message().endswith("fly 16 legs across it")
    done = manoeuvre_progress(fc, fc_prior=_prior(1.0))
    assert done.along_legs >= LEGS_PER_DIRECTION and done.across_legs >= LEGS_PER_DIRECTION
    assert done.done and done.fraction == 1.0 and "complete" in done.message()
    fractions = [
        manoeuvre_progress(_upto(fc, t), fc_prior=_prior(1.0)).fraction for t in range(5, 73, 5)
    ]
    assert fractions == sorted(fractions) and fractions[0] < 0.2


def test_the_pilot_is_told_what_the_simulator_flies() -> None:
    assert str(LEGS_PER_DIRECTION) in MANOEUVRE
    assert scenarios.CALIBRATION_LEGS == LEGS_PER_DIRECTION
    assert f"{scenarios.CALIBRATION_LEG_M:g} m legs" in MANOEUVRE
    assert f"every {scenarios.CALIBRATION_LEG_S:g} s" in MANOEUVRE
    assert str(LEGS_PER_DIRECTION) in scenarios.SCENARIOS["calibration"].description


@pytest.mark.parametrize("bias_scale", [1.0, 4.0])
def test_the_predicted_sigma_tracks_the_estimate(bias_scale: float) -> None:
    """Prediction (FC poses, the profile's bias figures) against the estimator's σ (the data's
    bias level, FC against a LiDAR) at points through the manoeuvre."""
    fc, _ = fc_flight("calibration", 5, 72.0, bias_scale)
    for seconds in (30.0, 50.0, 72.0):
        predicted = manoeuvre_progress(_upto(fc, seconds), fc_prior=_prior(bias_scale))
        fit = fit_rotation(flight_windows("calibration", 5, seconds, bias_scale))
        reported = math.hypot(fit.sigma_rad, ODOMETRY_ROTATION_SIGMA_RAD)  # as estimate_motion
        assert predicted.predicted_sigma_rad == pytest.approx(reported, rel=0.35), seconds


def test_a_hover_and_a_turn_on_the_spot_show_no_progress() -> None:
    progress = manoeuvre_progress(_fc("static", 1, 20.0))
    assert progress == ManoeuvreProgress(math.inf, 0, 0, 0.0)
    assert "no motion" in progress.message()
    assert manoeuvre_progress(PoseSeries(np.empty(0, np.int64), np.empty((0, 4, 4)))).fraction == 0


def test_only_the_last_two_minutes_count() -> None:
    fc = _fc("calibration", 2, 200.0)
    recent = fc.stamps_ns >= fc.stamps_ns[-1] - round(MAX_HISTORY_S * 1e9)
    progress = manoeuvre_progress(fc)
    last = manoeuvre_progress(PoseSeries(fc.stamps_ns[recent], fc.T[recent]))
    assert (progress.along_legs, progress.across_legs) == (last.along_legs, last.across_legs)
    assert progress.predicted_sigma_rad == pytest.approx(last.predicted_sigma_rad, rel=0.01)
    assert progress.along_legs + progress.across_legs <= MAX_HISTORY_S / 2.0  # a leg per 2 s


def test_poses_out_of_order_are_refused() -> None:
    fc = _upto(_fc("calibration", 3, 72.0), 10.0)
    with pytest.raises(CalibrationError, match="increasing"):
        manoeuvre_progress(PoseSeries(fc.stamps_ns[::-1].copy(), fc.T[::-1].copy()))
