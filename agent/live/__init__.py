"""The live onboard agent (DESIGN §1, issue #4): a sensor source paced in real time, the same
registration/odometry as ``tam process``, an onboard raw recorder and the Zenoh publisher."""

from __future__ import annotations

from agent.live.agent import LiveAgent, run_agent_sim
from agent.live.errors import LiveError
from agent.live.pipeline import LivePipeline, PoseEstimate
from agent.live.publisher import ZenohPublisher
from agent.live.recorder import DEFAULT_RECORD_DIR, OnboardRecorder
from agent.live.sources import SensorSource, SimSource

__all__ = [
    "DEFAULT_RECORD_DIR",
    "LiveAgent",
    "LiveError",
    "LivePipeline",
    "OnboardRecorder",
    "PoseEstimate",
    "SensorSource",
    "SimSource",
    "ZenohPublisher",
    "run_agent_sim",
]
