"""The rate prior: fused with the data's solution by their information, gated out on a snap."""

from __future__ import annotations

import numpy as np
import pytest

from agent.odometry.config import MatchingConfig
from agent.odometry.pose_graph import twist_transport
from agent.odometry.rate_prior import RatePrior

CONFIG = MatchingConfig(rate_prior_sigma_m=0.005, rate_prior_sigma_rad=1e-3)


def _prior(mean: np.ndarray) -> RatePrior:
    return RatePrior.carried(mean, 1.0, np.eye(6), CONFIG)


def test_the_fusion_weighs_data_and_prior_by_their_information() -> None:
    mean = np.array([0.0, 0.0, 1e-3, 0.02, 0.0, 0.0])
    prior = _prior(mean)
    # The data fix y and z to 1 mm but x only to 5 mm (the prior's σ): x meets halfway.
    sigma_data = np.array([1e-4, 1e-4, 1e-3, 0.005, 0.001, 0.001])
    information = np.diag(1.0 / sigma_data**2)
    xi = np.array([0.0, 0.0, 1e-3, 0.03, 0.002, 0.0])
    step = prior.fusion_step(xi, information)
    assert step is not None
    fused = xi + step
    assert fused[3] == pytest.approx(0.025)
    # where the data are 5x surer, the prior moves them by 1/26 of the gap
    assert fused[4] == pytest.approx(0.002 * (1 - 1 / 26))
    assert fused[2] == pytest.approx(1e-3)  # agreeing: nothing moves


def test_a_direction_the_data_do_not_fix_takes_the_carried_rate() -> None:
    mean = np.array([0.0, 0.0, 0.0, 0.015, 0.0, 0.0])
    information = np.diag([1e8, 1e8, 1e8, 1e-2, 1e6, 1e6])  # x: nothing but a vague prior
    step = _prior(mean).fusion_step(np.zeros(6), information)
    assert step is not None
    np.testing.assert_allclose(step, mean, atol=1e-6)


def test_a_snap_back_onto_the_map_is_not_held_back() -> None:
    """A sweep that re-finds the map after a 12 cm drift: the data (σ 3 mm) and the carried rate
    disagree by ~20σ, so the data's solution stands."""
    information = np.diag([1e8] * 3 + [1.0 / 0.003**2] * 3)
    xi = np.array([0.0, 0.0, 0.0, -0.12, 0.0, 0.0])
    assert _prior(np.zeros(6)).fusion_step(xi, information) is None
    # ...while a disagreement within the gate (4σ) is fused
    assert _prior(np.zeros(6)).fusion_step(xi / 10, information) is not None


def test_the_rate_is_carried_over_a_longer_sweep_and_to_its_pivot() -> None:
    previous = np.array([0.0, 0.0, 2e-3, 0.01, 0.0, 0.0])
    A = twist_transport(np.zeros(3), np.array([1.0, 0.0, 0.0]))
    prior = RatePrior.carried(previous, 1.5, A, CONFIG)
    np.testing.assert_allclose(prior.mean, 1.5 * A @ previous)
    assert prior.mean[4] != 0.0  # a yaw rate about another pivot is also a sideways move
    np.testing.assert_allclose(np.diag(prior.information)[3:], 1.0 / 0.005**2)
    assert prior.gate_sigma == CONFIG.rate_prior_gate_sigma
