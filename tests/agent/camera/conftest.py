"""Camera fixtures: the orbit simulator (built once) and a sim camera with a marker in view."""

from __future__ import annotations

import numpy as np
import pytest

from agent.camera.render import Marker
from agent.camera.sim_camera import SimCamera
from agent.sim.scenarios import SCENARIOS
from agent.sim.simulator import HangarSimulator
from shared import se3

EXPOSURE_OFFSET_S = 20.0
"""Into the orbit: beside the wing, the fuselage in view."""
MARKER_IN_CAMERA_M = (0.8, -0.4, 5.0)
"""Marker position in the camera frame at the exposure (right, up, 5 m ahead)."""


@pytest.fixture(scope="session")
def orbit_sim() -> HangarSimulator:
    return HangarSimulator(SCENARIOS["orbit"], seed=0)


@pytest.fixture(scope="session")
def exposure_ns(orbit_sim: HangarSimulator) -> int:
    return orbit_sim.start_ns + round(EXPOSURE_OFFSET_S * 1e9)


@pytest.fixture(scope="session")
def marker_camera(orbit_sim: HangarSimulator, exposure_ns: int) -> SimCamera:
    """A sim camera with a marker sphere placed 5 m ahead of it at ``exposure_ns``."""
    plain = SimCamera(orbit_sim)
    T_odom_camera = plain.T_odom_camera_true(exposure_ns)
    centre = se3.transform_points(T_odom_camera, np.array([MARKER_IN_CAMERA_M]))[0]
    marker = Marker((float(centre[0]), float(centre[1]), float(centre[2])), 0.15)
    return SimCamera(orbit_sim, markers=(marker,))
