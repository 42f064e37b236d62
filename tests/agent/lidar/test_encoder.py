"""θ from the servo's encoder readings: the local line fit against tick rounding, its fallbacks,
and that a sweep's θ is the same fed live (reading by reading) as offline (all at once)."""

from __future__ import annotations

import numpy as np
import pytest

from agent.lidar.encoder import EncoderTrack
from agent.lidar.sweeps import Scan, SweepAssembler
from agent.odometry.config import RegistrationConfig
from agent.sim import laser_geometry as lg
from agent.sim.servo import ENCODER_TICK_RAD, ServoModel

NS = 1_000_000_000


def _servo_readings(seconds: float, seed: int = 3) -> tuple[ServoModel, np.ndarray, np.ndarray]:
    """The simulator's MX-28: 150 Hz, jittered sampling instants, whole ticks, wrapped at 2π."""
    servo = ServoModel(np.random.default_rng(seed))
    times_s, raw_rad, _ = servo.readings(0.0, seconds, np.random.default_rng(seed + 1))
    return servo, np.round(times_s * NS).astype(np.int64), raw_rad


def _true_theta(servo: ServoModel, track: EncoderTrack, t_ns: np.ndarray) -> np.ndarray:
    """The shaft angle in the track's unwrapping (whole turns dropped by the first reading)."""
    first = servo.angle(np.array([track._t_ns[0] / NS]))[0]
    turns = np.round((track._angle_rad[0] - first) / (2 * np.pi)) * 2 * np.pi
    return servo.angle(t_ns / NS) + turns + track.zero_angle_rad


def test_local_fit_averages_the_tick_rounding_that_interpolation_keeps() -> None:
    servo, stamps, raw = _servo_readings(30.0)
    fitted = EncoderTrack(0.3, keep_s=0.0)
    interpolated = EncoderTrack(0.3, keep_s=0.0, smoothing_s=0.0)
    for track in (fitted, interpolated):
        track.append(stamps, raw)
    beams = np.arange(1 * NS, 29 * NS, 1_000_003)  # a beam a millisecond, away from the ends

    def error_deg(track: EncoderTrack) -> np.ndarray:
        return np.degrees(track.theta_rad(beams) - _true_theta(servo, track, beams))

    err_fit, err_int = error_deg(fitted), error_deg(interpolated)
    tick_deg = np.degrees(ENCODER_TICK_RAD)
    assert np.abs(err_int).max() > 0.3 * tick_deg  # rounding is there to remove: can fail
    assert np.abs(err_fit).max() < 0.25 * tick_deg
    assert np.sqrt(np.mean(err_fit**2)) < 0.3 * np.sqrt(np.mean(err_int**2))

    # ...and adds no error that survives a sweep's averaging (a line would: it bends with the
    # speed's slow ripple)
    def sweep_scale_rms(err: np.ndarray) -> float:
        return float(np.sqrt(np.mean(np.convolve(err, np.ones(1000) / 1000, "valid") ** 2)))

    assert sweep_scale_rms(err_fit) < 1.2 * sweep_scale_rms(err_int)


def test_exact_readings_are_reproduced_and_sparse_ones_interpolated() -> None:
    track = EncoderTrack(0.1, smoothing_s=0.25)
    stamps = np.arange(0, 2 * NS, NS // 150, dtype=np.int64)
    track.append(stamps, np.mod(0.5 + np.pi * stamps / NS, 2 * np.pi))
    t = np.array([[0, NS // 3], [NS, 2 * NS - NS // 150]], dtype=np.int64)
    theta = track.theta_rad(t)
    assert theta.shape == (2, 2)
    np.testing.assert_allclose(theta, 0.6 + np.pi * t / NS, atol=1e-9)

    sparse = EncoderTrack(smoothing_s=0.25)
    sparse.append([0, NS], [0.0, 1.0])  # two readings: nothing to fit, interpolated
    assert float(sparse.theta_rad(NS // 4)) == pytest.approx(0.25)
    with pytest.raises(ValueError, match="smoothing_s"):
        EncoderTrack(smoothing_s=-0.1)


def test_theta_settles_a_window_after_the_beam() -> None:
    """θ at t is final once the readings reach a window past the first reading at or after t."""
    track = EncoderTrack(smoothing_s=0.25)
    assert not track.settled(0)
    track.append([0, NS // 2, NS], [0.0, 0.5, 1.0])
    assert track.settled(NS // 4)  # next reading 0.5 s, readings up to 1 s ≥ 0.75 s
    assert not track.settled(NS // 2 + 1)  # next reading 1 s: needs 1.25 s
    assert not track.settled(NS + 1)  # no reading after it yet


def test_live_and_offline_assembly_read_the_same_theta() -> None:
    """Scans and readings interleaved as they arrive live give the sweeps an offline pass over
    the whole log gives (the assembler waits for the window past each scan)."""
    _, stamps, raw = _servo_readings(6.0)
    scans = [Scan(int(t), np.full(1081, 5.0)) for t in np.arange(NS // 10, 5 * NS, 25_000_000)]
    config = RegistrationConfig()

    offline_track = EncoderTrack(keep_s=0.0)
    offline_track.append(stamps, raw)
    offline = SweepAssembler(offline_track, lg.T_BASE_LASER_MOUNT, config)
    bulk = [s for scan in scans for s in offline.add_scan(scan)]

    live_track = EncoderTrack()
    live = SweepAssembler(live_track, lg.T_BASE_LASER_MOUNT, config)
    streamed = []
    events = sorted(
        [(int(t), 0, i) for i, t in enumerate(stamps)]
        + [(s.stamp_ns + 27_000_000, 1, i) for i, s in enumerate(scans)]  # a scan arrives late
    )
    for _, kind, i in events:
        if kind == 0:
            live_track.append(stamps[i : i + 1], raw[i : i + 1])
            streamed.extend(live.poll())
        else:
            streamed.extend(live.add_scan(scans[i]))
    assert len(bulk) >= 4 and [s.index for s in streamed] == [s.index for s in bulk]
    for a, b in zip(streamed, bulk, strict=True):
        np.testing.assert_allclose(a.theta_rad, b.theta_rad, rtol=0, atol=1e-12)
