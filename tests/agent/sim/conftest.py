"""Shared simulator fixtures (built once per test session: the world and scenarios are pure)."""

from __future__ import annotations

import pytest

from agent.sim.scenarios import SCENARIOS
from agent.sim.simulator import HangarSimulator


@pytest.fixture(scope="session")
def orbit_sim() -> HangarSimulator:
    return HangarSimulator(SCENARIOS["orbit"], seed=0)


@pytest.fixture(scope="session")
def static_sim() -> HangarSimulator:
    return HangarSimulator(SCENARIOS["static"], seed=0)
