"""RO drifts like a flight controller's: ~1–2 m APE over a 180 s orbit (thesis Table 11-1)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from agent.cli.main import main
from agent.rawlog import RawLogReader
from agent.sim.errors import SimError
from agent.sim.flight_controller import FcNoise
from agent.sim.runner import write_sim_log
from agent.sim.samples import FcSample, GroundTruthSample, ImuSample
from agent.sim.scenarios import SCENARIOS
from agent.sim.simulator import HangarSimulator
from agent.sim.trajectory import GRAVITY_M_S2


def _fc_and_truth(seed: int, duration_s: float) -> tuple[list[FcSample], list[GroundTruthSample]]:
    sim = HangarSimulator(SCENARIOS["orbit"], seed)
    fc, gt = [], []
    for event in sim.events(duration_s, include_scans=False):
        if isinstance(event, FcSample):
            fc.append(event)
        elif isinstance(event, GroundTruthSample):
            gt.append(event)
    return fc, gt


def ape_rmse_m(fc: list[FcSample], gt: list[GroundTruthSample]) -> float:
    """Position RMSE after aligning RO's first pose onto the truth's first pose."""
    ro = np.array([s.T_odom_base_ro for s in fc])
    true = np.array([s.T_odom_base_true for s in gt])
    align = true[0] @ np.linalg.inv(ro[0])
    p_ro = ro[:, :3, 3] @ align[:3, :3].T + align[:3, 3]
    return float(np.sqrt(np.mean(np.sum((p_ro - true[:, :3, 3]) ** 2, axis=1))))


def test_ro_drifts_one_to_two_metres_over_a_180_s_orbit() -> None:
    rmse = []
    for seed in range(4):
        fc, gt = _fc_and_truth(seed, 180.0)
        assert len(fc) == len(gt) == 18_000
        rmse.append(ape_rmse_m(fc, gt))
    assert all(0.6 < r < 3.0 for r in rmse), rmse
    assert 1.0 <= float(np.mean(rmse)) <= 2.0, rmse


def test_ro_is_right_at_first_and_its_twist_is_body_frame() -> None:
    fc, gt = _fc_and_truth(5, 10.0)
    np.testing.assert_allclose(
        fc[0].T_odom_base_ro[:3, 3], gt[0].T_odom_base_true[:3, 3], atol=0.01
    )
    # Body-frame velocity rotated into odom matches the truth's finite-difference velocity.
    i = 500
    dt = (gt[i + 1].stamp_ns - gt[i - 1].stamp_ns) / 1e9
    v_true = (gt[i + 1].T_odom_base_true[:3, 3] - gt[i - 1].T_odom_base_true[:3, 3]) / dt
    v_ro = gt[i].T_odom_base_true[:3, :3] @ fc[i].linear_velocity_base
    assert np.linalg.norm(v_ro - v_true) < 0.15
    assert np.linalg.norm(v_true) > 0.5


def test_imu_measures_gravity_while_flying_level() -> None:
    sim = HangarSimulator(SCENARIOS["static"], 0)
    imu = [e for e in sim.events(2.0, include_scans=False) if isinstance(e, ImuSample)]
    accel = np.mean([s.linear_acceleration_base for s in imu], axis=0)
    np.testing.assert_allclose(accel, [0.0, 0.0, GRAVITY_M_S2], atol=0.02)
    assert len(imu) == 200


def _velocity_error_m_s(noise: FcNoise, seed: int = 3, duration_s: float = 60.0) -> np.ndarray:
    """The FC's body-velocity error (N, 3) over an orbit flown with ``noise``."""
    sim = HangarSimulator(SCENARIOS["orbit"], seed, fc_noise=noise)
    fc, gt = [], []
    for event in sim.events(duration_s, include_scans=False):
        if isinstance(event, FcSample):
            fc.append(event)
        elif isinstance(event, GroundTruthSample):
            gt.append(event)
    v_fc = np.array([s.linear_velocity_base for s in fc])
    state = sim.trajectory.state(np.array([sim.to_s(s.stamp_ns) for s in gt]))
    v_true = np.einsum("nji,nj->ni", state.R_odom_base, state.velocity)
    return np.asarray(v_fc - v_true)


def test_the_velocity_bias_scale_makes_a_better_or_worse_flight_controller() -> None:
    nominal = FcNoise()
    worse = nominal.with_velocity_bias_scale(4.0)
    assert worse.velocity_bias_m_s == 4.0 * nominal.velocity_bias_m_s
    assert dataclasses.replace(worse, velocity_bias_m_s=nominal.velocity_bias_m_s) == nominal
    with pytest.raises(SimError):
        nominal.with_velocity_bias_scale(-1.0)
    # Same seed, same draws: the slow part of the error (1 s means) scales by 4, the white not.
    slow = [
        _velocity_error_m_s(n)[: 6000 // 100 * 100].reshape(-1, 100, 3).mean(axis=1)
        for n in (nominal, worse)
    ]
    ratio = np.std(slow[1]) / np.std(slow[0])
    assert 3.0 < ratio < 4.2


def test_a_sim_log_records_the_flight_controller_it_flew(tmp_path: Path) -> None:
    out = tmp_path / "worse.mcap"
    assert main(["sim", "--duration", "0.3", "--seed", "1", "--out", str(out),
                 "--fc-bias-scale", "4", "--no-progress"]) == 0  # fmt: skip
    simulation = RawLogReader(out).metadata()["simulation"]
    assert float(simulation["fc_velocity_bias_m_s"]) == pytest.approx(0.06)
    with pytest.raises(SimError, match="fc-bias-scale"):
        write_sim_log("orbit", 0.3, 1, tmp_path / "bad.mcap", fc_velocity_bias_scale=-2.0)
