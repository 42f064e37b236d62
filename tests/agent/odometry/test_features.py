from __future__ import annotations

import numpy as np

from agent.lidar.encoder import EncoderTrack
from agent.lidar.sweeps import SweepAssembler
from agent.odometry.config import RegistrationConfig
from shared import se3
from tests.agent.odometry.room import (
    T_BASE_MOUNT,
    distance_to_room_edges,
    distance_to_room_faces,
    simulate_scans,
)

POSITION = np.array([0.7, 0.4, 1.3])


def _static(t_ns: np.ndarray) -> np.ndarray:
    T = se3.from_rotvec_translation([0.0, 0.0, 0.3], POSITION)
    return np.broadcast_to(T, (np.size(t_ns), 4, 4))


def _one_sweep(noise_m: float = 0.01):
    scans, enc_t, enc_raw = simulate_scans(_static, 90, noise_m=noise_m)
    encoder = EncoderTrack()
    encoder.append(enc_t, enc_raw)
    assembler = SweepAssembler(encoder, T_BASE_MOUNT, RegistrationConfig())
    sweeps = [s for scan in scans for s in assembler.add_scan(scan)]
    assert len(sweeps) >= 1
    return sweeps[0]


def _odom(points_base: np.ndarray) -> np.ndarray:
    T = _static(np.zeros(1))[0]
    return se3.transform_points(T, points_base)


def test_sweep_is_a_half_turn_of_about_forty_scans() -> None:
    sweep = _one_sweep()
    assert 38 <= sweep.scan_count <= 41
    spread = np.nanmax(sweep.theta_rad) - np.nanmin(sweep.theta_rad)
    assert np.pi - 0.1 < spread < np.pi + 0.1


def test_points_lie_on_the_room_walls() -> None:
    sweep = _one_sweep(noise_m=0.0)
    valid = np.isfinite(sweep.ranges_m)
    pts = _odom(sweep.points_base[valid])
    assert np.percentile(distance_to_room_faces(pts), 99) < 1e-3


def test_extreme_corners_on_edges_and_extreme_surfaces_on_planes() -> None:
    sweep = _one_sweep()
    f = sweep.features
    corners = _odom(sweep.points_base[f.extreme_corner])
    surfaces = _odom(sweep.points_base[f.extreme_surface])
    assert len(corners) >= 20 and len(surfaces) >= 100
    corner_edge = distance_to_room_edges(corners)
    assert np.median(corner_edge) < 0.1
    assert np.mean(corner_edge < 0.25) > 0.9
    surface_edge = distance_to_room_edges(surfaces)
    assert np.mean(surface_edge > 0.1) > 0.95
    assert np.percentile(distance_to_room_faces(surfaces), 95) < 0.03


def test_invalid_ranges_are_never_features() -> None:
    sweep = _one_sweep()
    f = sweep.features
    invalid = ~np.isfinite(sweep.ranges_m)
    for mask in (f.extreme_corner, f.corner, f.extreme_surface, f.surface):
        assert not np.any(mask & invalid)
