"""Degenerate scenes keep RO where the scene says nothing; standing still accumulates no error."""

from __future__ import annotations

import numpy as np

from agent.lidar.encoder import EncoderTrack
from agent.lidar.sweeps import SweepAssembler
from agent.odometry.config import MappingConfig, TamConfig
from agent.odometry.tracker import LidarOdometry, SweepResult
from shared import se3
from tests.agent.odometry.room import START_NS, T_BASE_MOUNT, simulate_scans

OPEN_FLOOR = (np.array([-1e4, -1e4, 0.0]), np.array([1e4, 1e4, 1e4]))
"""Only a floor within the laser's 30 m: nothing fixes x, y or yaw."""
POSITION = np.array([0.3, 0.2, 1.2])


def _static(t_ns: np.ndarray) -> np.ndarray:
    T = se3.from_rotvec_translation([0.0, 0.0, 0.1], POSITION)
    return np.broadcast_to(T, (np.size(t_ns), 4, 4)).copy()


def _ro_drifting(t_ns: np.ndarray, drift_m_s: np.ndarray) -> np.ndarray:
    dt = (np.asarray(t_ns, dtype=np.float64) - START_NS) / 1e9
    T = _static(t_ns)
    T[:, :3, 3] += dt[:, None] * drift_m_s
    return T


def _run(
    room: tuple[np.ndarray, np.ndarray] | None, drift_m_s: np.ndarray, scans: int
) -> tuple[list[SweepResult], LidarOdometry]:
    kwargs = {"room": room} if room is not None else {}
    scan_list, enc_t, enc_raw = simulate_scans(_static, scans, noise_m=0.005, seed=1, **kwargs)
    encoder = EncoderTrack()
    encoder.append(enc_t, enc_raw)
    config = TamConfig(mapping=MappingConfig(enabled=False))
    assembler = SweepAssembler(encoder, T_BASE_MOUNT, config.registration)
    odom = LidarOdometry(config)
    ro_t = START_NS + np.arange(0, (scans + 10) * 25_000_000, 10_000_000)
    odom.ro.append(ro_t, _ro_drifting(ro_t, drift_m_s))
    results = [odom.process(s) for scan in scan_list for s in assembler.add_scan(scan)]
    return results, odom


def test_unconstrained_directions_are_flagged_and_kept_at_ro() -> None:
    drift = np.array([0.05, 0.05, 0.04])  # RO drifts along the floor and in height
    results, odom = _run(OPEN_FLOOR, drift, 130)
    assert all(r.health.degenerate_directions >= 3 for r in results[1:])
    errors, ro_errors = [], []
    for r in (results[1], results[-1]):
        T_ro = odom.ro.at(r.correction.t1_ns)[0]
        errors.append((r.correction.C_end @ T_ro)[:3, 3] - POSITION)
        ro_errors.append(T_ro[:3, 3] - POSITION)
    # the floor fixes the height: RO's height error grows, TAM's does not...
    assert ro_errors[1][2] - ro_errors[0][2] > 0.04
    assert abs(errors[1][2] - errors[0][2]) < 0.005
    # ...but says nothing along itself: TAM keeps RO there instead of inventing motion
    np.testing.assert_allclose(errors[1][:2], ro_errors[1][:2], atol=0.005)


def test_standing_still_accumulates_no_error() -> None:
    drift = np.array([0.02, -0.015, 0.01])  # a hovering FC's slow drift
    results, odom = _run(None, drift, 250)
    assert len(results) >= 5
    assert all(r.health.still for r in results[2:])
    # The first sweep has no reference: its RO error (half a sweep of drift) stays; after it
    # the pose is held while RO walks off.
    # (Final poses: the first sweeps' results are redone once the first sweep is re-deskewed.)
    first, last = odom.corrected_poses([results[1].correction.t1_ns, results[-1].correction.t1_ns])
    T_ro = odom.ro.at(results[-1].correction.t1_ns)[0]
    assert np.linalg.norm(T_ro[:3, 3] - POSITION) > 0.1
    growth = last[:3, 3] - first[:3, 3]
    assert np.linalg.norm(growth) < 0.002
