"""Hangar simulator: world, sensors (Hokuyo, MX-28, flight controller) and scenarios."""

from __future__ import annotations

from agent.sim.errors import SimError
from agent.sim.samples import (
    EncoderSample,
    FcSample,
    GroundTruthSample,
    ImuSample,
    ScanSample,
    SimEvent,
)
from agent.sim.scenarios import SCENARIOS, Scenario
from agent.sim.simulator import HangarSimulator

__all__ = [
    "SCENARIOS",
    "EncoderSample",
    "FcSample",
    "GroundTruthSample",
    "HangarSimulator",
    "ImuSample",
    "ScanSample",
    "Scenario",
    "SimError",
    "SimEvent",
]
