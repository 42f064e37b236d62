"""The simulator's event stream: ordering, rates, encoder format, reproducibility."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from agent.sim import laser_geometry as lg
from agent.sim.errors import SimError
from agent.sim.samples import EncoderSample, FcSample, GroundTruthSample, ImuSample, ScanSample
from agent.sim.scenarios import SCENARIOS
from agent.sim.servo import ENCODER_TICK_RAD, VELOCITY_UNIT_RAD_S
from agent.sim.simulator import DEFAULT_START_NS, HangarSimulator


def test_events_are_time_ordered_at_the_sensor_rates(orbit_sim: HangarSimulator) -> None:
    events = list(orbit_sim.events(2.0))
    stamps = np.array([e.stamp_ns for e in events])
    assert np.all(np.diff(stamps) >= 0)
    assert stamps[0] >= DEFAULT_START_NS and stamps[-1] < DEFAULT_START_NS + 2 * 10**9
    counts = Counter(type(e) for e in events)
    assert counts[ScanSample] == 80
    assert counts[FcSample] == counts[GroundTruthSample] == counts[ImuSample] == 200
    assert counts[EncoderSample] >= 200


def test_encoder_wraps_quantised_and_reports_pi_rad_s(orbit_sim: HangarSimulator) -> None:
    enc = [e for e in orbit_sim.events(3.0, include_scans=False) if isinstance(e, EncoderSample)]
    pos = np.array([e.position_rad for e in enc])
    assert pos.min() >= 0.0 and pos.max() < 2 * np.pi
    np.testing.assert_allclose(pos / ENCODER_TICK_RAD, np.round(pos / ENCODER_TICK_RAD), atol=1e-9)
    assert np.sum(np.diff(pos) < -np.pi) in (1, 2)  # 3 s at π rad/s: 1.5 turns
    turned = np.unwrap(pos)[-1] - pos[0]
    assert abs(turned - np.pi * (enc[-1].stamp_ns - enc[0].stamp_ns) / 1e9) < 0.03
    vel = np.array([e.velocity_rad_s for e in enc])
    np.testing.assert_allclose(vel, np.pi, rtol=0.01)
    np.testing.assert_allclose(vel / VELOCITY_UNIT_RAD_S, np.round(vel / VELOCITY_UNIT_RAD_S))
    dt = np.diff([e.stamp_ns for e in enc]) / 1e9
    assert dt.max() < 0.01 and dt.min() > 0.0  # ≥ 100 Hz, jittered, ordered


def test_true_theta_is_encoder_plus_zero_angle(orbit_sim: HangarSimulator) -> None:
    enc = next(e for e in orbit_sim.events(1.0) if isinstance(e, EncoderSample))
    theta = orbit_sim.servo.angle(np.array([orbit_sim.to_s(enc.stamp_ns)]))[0]
    wrapped = np.mod(theta, 2 * np.pi)
    assert abs(wrapped - enc.position_rad) <= ENCODER_TICK_RAD / 2 + 1e-9
    truth_theta = orbit_sim.lidar.beam_truth(orbit_sim.to_s(enc.stamp_ns)).theta_rad[0]
    assert truth_theta - theta == pytest.approx(orbit_sim.true_zero_angle_rad)
    assert orbit_sim.true_zero_angle_rad == SCENARIOS["orbit"].zero_angle_rad != 0.0
    np.testing.assert_array_equal(orbit_sim.T_base_laser_mount, lg.T_BASE_LASER_MOUNT)


def _fingerprint(sim: HangarSimulator) -> list[float]:
    out: list[float] = []
    for e in sim.events(0.3):
        if isinstance(e, ScanSample):
            out.append(float(np.nansum(np.where(np.isfinite(e.ranges), e.ranges, 0.0))))
        elif isinstance(e, FcSample):
            out.append(float(e.T_odom_base_ro[0, 3]))
        elif isinstance(e, EncoderSample):
            out.append(float(e.stamp_ns % 10**7))
    return out


def test_same_seed_reproduces_and_another_seed_differs() -> None:
    orbit = SCENARIOS["orbit"]
    a = _fingerprint(HangarSimulator(orbit, 11))
    assert a == _fingerprint(HangarSimulator(orbit, 11))
    assert a != _fingerprint(HangarSimulator(orbit, 12))
    sim = HangarSimulator(orbit, 11)
    assert _fingerprint(sim) == _fingerprint(sim)  # each events() call starts afresh


def test_start_stamp_and_bad_input() -> None:
    sim = HangarSimulator(SCENARIOS["static"], 0, start_ns=5 * 10**9)
    first = next(iter(sim.events(0.1)))
    assert 5 * 10**9 <= first.stamp_ns < 5 * 10**9 + 10**7
    with pytest.raises(SimError):
        list(sim.events(-1.0))
    with pytest.raises(SimError):
        HangarSimulator(SCENARIOS["static"], 0, start_ns=-1)
