"""The live onboard agent: a sensor source (the drivers, or the simulator paced in real time:
:mod:`agent.live.sim_source`, not imported here so the hardware path never loads the
simulator), the same registration/odometry as ``tam process``, an onboard raw recorder and the
Zenoh publisher."""

from __future__ import annotations

from agent.live.agent import LiveAgent, run_agent_sim
from agent.live.errors import LiveError
from agent.live.pipeline import LivePipeline, PoseEstimate
from agent.live.publisher import ZenohPublisher
from agent.live.recorder import DEFAULT_RECORD_DIR, OnboardRecorder
from agent.live.sources import SensorSource

__all__ = [
    "DEFAULT_RECORD_DIR",
    "LiveAgent",
    "LiveError",
    "LivePipeline",
    "OnboardRecorder",
    "PoseEstimate",
    "SensorSource",
    "ZenohPublisher",
    "run_agent_sim",
]
