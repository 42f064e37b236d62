"""One sweep of the orbit rendered from above shows the aircraft and the hangar walls."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image

from agent.sim.aircraft import FUSELAGE_RADIUS_M, NOSE_X_M
from agent.sim.hangar import HANGAR_HALF_LENGTH_M, HANGAR_HALF_WIDTH_M
from agent.sim.render import render_top_view
from agent.sim.simulator import SCANS_PER_SWEEP, HangarSimulator

SWEEP_START_S = 48.0
"""Behind the tail, 9 m up: the sweep sees the fuselage top and the walls."""


def test_one_sweep_top_view_shows_fuselage_and_walls(
    orbit_sim: HangarSimulator, tmp_path: Path
) -> None:
    points = orbit_sim.sweep_points_odom(SWEEP_START_S, SCANS_PER_SWEEP)
    assert points.shape[0] > 30_000
    out = Path(os.environ.get("TAM_SIM_RENDER_PATH", tmp_path / "sweep_top_view.png"))
    image = render_top_view(points, out)
    on_disk = np.asarray(Image.open(out))
    np.testing.assert_array_equal(on_disk, image)
    lit = np.any(image != image[0, 0], axis=2)
    assert 0.01 < lit.mean() < 0.9
    # The aircraft: points on the fuselage (above the floor, within its footprint).
    x, y, z = points.T
    on_fuselage = (np.abs(y) < FUSELAGE_RADIUS_M) & (np.abs(x) < NOSE_X_M) & (z > 2.0)
    assert on_fuselage.sum() > 500
    assert np.ptp(x[on_fuselage]) > 15.0  # seen along much of its length
    # The hangar: points on at least two walls.
    near_side = np.abs(np.abs(y) - HANGAR_HALF_WIDTH_M) < 0.1
    near_back = np.abs(x + HANGAR_HALF_LENGTH_M) < 0.1
    assert near_side.sum() > 100 and near_back.sum() > 100
