"""The FC-bias prior's default is a broad guess from typical flight controllers, not the
simulator's own figures; what each method can promise is said in one sentence each."""

from __future__ import annotations

import dataclasses

import pytest

from agent.calibration import PROMISES, CalibrationError, FcBiasPrior
from agent.calibration.result import METHODS
from agent.sim.flight_controller import FcNoise


def test_the_default_prior_is_not_the_simulators_flight_controller() -> None:
    prior, sim = FcBiasPrior(), FcNoise()
    assert (prior.sigma_m_s, prior.time_s) == (0.05, 60.0)  # PX4/ArduPilot indoor figures
    assert prior.sigma_m_s != sim.velocity_bias_m_s
    assert prior.time_s != sim.velocity_bias_time_constant_s
    with pytest.raises(dataclasses.FrozenInstanceError):
        prior.sigma_m_s = 0.1  # type: ignore[misc]


@pytest.mark.parametrize(("sigma", "time"), [(0.0, 30.0), (-0.01, 30.0), (0.01, float("nan"))])
def test_a_prior_that_is_no_level_is_refused(sigma: float, time: float) -> None:
    with pytest.raises(CalibrationError, match="FC bias prior"):
        FcBiasPrior(sigma, time)


def test_each_method_says_what_it_can_and_cannot_promise() -> None:
    assert set(PROMISES) == set(METHODS)
    for text in PROMISES.values():
        assert text.count(". ") == 0 and text.endswith(".")  # one sentence
    assert "1°" in PROMISES["wall"] and "tenth of a degree" in PROMISES["wall"]
    assert "manoeuvre" in PROMISES["motion"] and "σ" in PROMISES["motion"]
