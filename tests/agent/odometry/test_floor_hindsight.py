"""The frame's height from the first scans, and hindsight re-leveling on the whole flight's floor:
the pieces on synthetic floors, then ``tam process`` on a simulated orbit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from agent.evaluation.alignment import umeyama_rigid
from agent.odometry.config import LevelingConfig, TamConfig
from agent.odometry.floor_hindsight import (
    MAX_RELEVEL_DEG,
    MIN_SWEEPS,
    floor_sample,
    relevel,
    whole_floor_normal,
)
from agent.odometry.leveling import START_MIN_POINTS, FloorPlane, floor_at_start
from agent.odometry.motion_model import SweepCorrection
from agent.offline.log_data import load_raw_log
from agent.offline.process import process_log
from agent.sim.runner import write_sim_log
from agent.sim.scenarios import SCENARIOS
from agent.sim.simulator import HangarSimulator
from shared.timeutil import NS_PER_S

UP = np.array([0.0, 0.0, 1.0])
rng = np.random.default_rng(5)


def _floor_points(n: int, tilt_rad: tuple[float, float], height_m: float = 0.0) -> np.ndarray:
    """``n`` points of a floor tilted by (about x, about y) through (0, 0, height), 1 cm noise,
    spread ±20 m."""
    xy = rng.uniform(-20.0, 20.0, (n, 2))
    z = height_m + np.tan(tilt_rad[1]) * xy[:, 0] - np.tan(tilt_rad[0]) * xy[:, 1]
    return np.column_stack([xy, z + rng.normal(0.0, 0.01, n)])


def test_the_floor_height_comes_from_the_first_scans() -> None:
    floor = FloorPlane(UP, 0.006, 0.15)  # the whole sweep's fit: 6 mm too low (z = −0.006)
    first = _floor_points(200, (0.0, 0.0), height_m=0.0)
    moved = floor_at_start(floor, first)
    assert moved.normal is floor.normal and moved.band_m == floor.band_m
    assert abs(moved.offset_m) < 0.002  # now through the first scans' floor (z = 0)
    too_few = floor_at_start(floor, first[: START_MIN_POINTS - 1])
    assert too_few == floor
    with_clutter = np.concatenate(
        [first, first[:80] + np.array([0, 0, 0.5]), np.full((5, 3), np.nan)]
    )
    assert abs(floor_at_start(floor, with_clutter).offset_m) < 0.002  # a cart is not the floor


def test_the_whole_floors_normal_from_many_sweeps() -> None:
    tilt = (np.deg2rad(0.02), np.deg2rad(-0.015))
    samples = [_floor_points(400, tilt) for _ in range(MIN_SWEEPS)]
    samples[3] = np.concatenate(
        [samples[3], _floor_points(40, tilt) + np.array([0, 0, 0.12])]
    )  # a step
    normal = whole_floor_normal(samples)
    assert normal is not None
    expected = np.array([-np.tan(tilt[1]), np.tan(tilt[0]), 1.0])
    expected /= np.linalg.norm(expected)
    angle_deg = np.degrees(np.arccos(np.clip(normal @ expected, -1.0, 1.0)))
    assert angle_deg < 0.002
    assert whole_floor_normal(samples[: MIN_SWEEPS - 1]) is None  # too few sweeps
    one_spot = [s * np.array([0.05, 0.05, 1.0]) for s in samples]  # seen within a metre: no better
    assert whole_floor_normal(one_spot) is None


def test_a_sweeps_floor_sample_is_on_the_band_and_bounded() -> None:
    floor = FloorPlane(UP, 0.0, 0.15)
    grid = np.concatenate([_floor_points(3000, (0.0, 0.0)), _floor_points(500, (0, 0), 2.0)])
    grid[::7] = np.nan
    sample = floor_sample(grid.reshape(35, 100, 3), floor)
    assert 0 < len(sample) <= 400
    assert np.all(np.abs(sample[:, 2]) < 0.15)


def _corrections() -> list[SweepCorrection]:
    out = []
    C = np.eye(4)
    for k in range(5):
        xi = np.array([1e-4 * k, -2e-4, 3e-4, 0.01 * k, -0.02, 0.005])
        pivot = np.array([3.0 * k, 1.0, 4.0])
        out.append(SweepCorrection(k * NS_PER_S, (k + 1) * NS_PER_S, C.copy(), xi, pivot))
        C = out[-1].C_end
    return out


def test_releveling_rotates_every_pose_about_the_anchor_and_keeps_the_heading() -> None:
    corrections = _corrections()
    normal = Rotation.from_rotvec([np.deg2rad(0.02), np.deg2rad(-0.01), 0.0]).apply(UP)
    anchor = np.array([18.0, 3.0, 4.0])
    result = relevel(corrections, normal, anchor)
    assert result is not None
    moved, releveling = result
    L = releveling.C
    assert releveling.tilt_deg == pytest.approx(np.degrees(np.arccos(normal[2])))
    np.testing.assert_allclose(L[:3, :3] @ normal, UP, atol=1e-12)
    np.testing.assert_allclose(L[:3, :3] @ anchor + L[:3, 3], anchor, atol=1e-12)
    assert abs(Rotation.from_matrix(L[:3, :3]).as_rotvec()[2]) < 1e-12  # no turn about z
    for before, after in zip(corrections, moved, strict=True):
        t = np.linspace(before.t0_ns, before.t1_ns, 7)
        np.testing.assert_allclose(
            after.corrections_at(t), L @ before.corrections_at(t), atol=1e-12
        )
    steep = Rotation.from_rotvec([np.deg2rad(MAX_RELEVEL_DEG + 0.1), 0, 0]).apply(UP)
    assert relevel(corrections, steep, anchor) is None  # a sloped floor, not a leveling error


@pytest.fixture(scope="module")
def orbit_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("hindsight") / "orbit.mcap"
    write_sim_log("orbit", 40.0, 10, path, progress=False)
    return path


def _frame_tilt_and_height(log: Path, config: TamConfig) -> tuple[float, float, float | None]:
    """The trajectory's tilt (°) and mean height error (m) against the simulator's truth, and
    the re-leveling ``tam process`` reports."""
    result = process_log(load_raw_log(log), config)
    sim = HangarSimulator(SCENARIOS["orbit"], 10)
    stamps = result.trajectory.stamps_ns[::10]
    est = result.trajectory.T[::10, :3, 3]
    truth, _ = sim.trajectory.poses((stamps - sim.start_ns) / NS_PER_S)
    A = umeyama_rigid(est, truth)
    tilt_deg = float(np.degrees(np.arccos(np.clip(A[2, 2], -1.0, 1.0))))
    return tilt_deg, float(np.mean(est[:, 2] - truth[:, 2])), result.releveled_deg


def test_tam_process_levels_on_the_flights_floor_and_anchors_its_height(orbit_log: Path) -> None:
    """Seed 10 is one whose first sweep left 0.025° of tilt and 1.9 cm of height (measured)."""
    off = TamConfig(
        leveling=LevelingConfig(level_redeskewed=False, hindsight=False, height_scans=0)
    )
    forward = TamConfig(leveling=LevelingConfig(hindsight=False, height_scans=0))
    tilt_off, height_off, releveled_off = _frame_tilt_and_height(orbit_log, off)
    tilt_forward, _, releveled_forward = _frame_tilt_and_height(orbit_log, forward)
    tilt_on, height_on, releveled_on = _frame_tilt_and_height(orbit_log, TamConfig())
    assert tilt_off > 0.012  # what the first sweep's floor as RO deskewed it leaves (can fail)
    assert tilt_forward < 0.5 * tilt_off  # leveled on the re-deskewed sweep: live gets it too
    assert tilt_on < 0.5 * tilt_off
    assert abs(height_on) < 0.5 * abs(height_off)
    assert releveled_off is None and releveled_forward is None
    assert releveled_on is not None and releveled_on < 0.5 * tilt_off  # what was left over
