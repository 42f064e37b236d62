"""Simulated raw logs with a known true zero angle and a mis-set recorded one (built once)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from agent.sim.runner import write_sim_log

STATIC_TRUE_RAD = math.radians(7.3)
ORBIT_TRUE_RAD = math.radians(-12.4)
RECORDED_RAD = 0.0375
"""What the (mis-set) agent wrote in the calibration metadata: the estimators' start."""


@pytest.fixture(scope="session")
def static_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The static hover as a pilot holds it: nose square to the wall to about 1°."""
    out = tmp_path_factory.mktemp("cal") / "static.mcap"
    write_sim_log("static", 14.0, 3, out, progress=False, zero_angle_true_rad=STATIC_TRUE_RAD,
                  zero_angle_recorded_rad=RECORDED_RAD)  # fmt: skip
    return out


@pytest.fixture(scope="session")
def square_static_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The static hover exactly square to the wall (a jig): the wall fit's own accuracy."""
    out = tmp_path_factory.mktemp("cal") / "square.mcap"
    write_sim_log("static", 14.0, 3, out, progress=False, zero_angle_true_rad=STATIC_TRUE_RAD,
                  zero_angle_recorded_rad=RECORDED_RAD, heading_sigma_rad=0.0)  # fmt: skip
    return out


@pytest.fixture(scope="session")
def orbit_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cal") / "orbit.mcap"
    write_sim_log("orbit", 30.0, 4, out, progress=False, zero_angle_true_rad=ORBIT_TRUE_RAD,
                  zero_angle_recorded_rad=RECORDED_RAD)  # fmt: skip
    return out
