"""RO's heading blended with the gyro's: the fast wander is the gyro's, the rest RO's."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from agent.odometry.gyro import GyroTrack
from agent.odometry.heading_blend import GYRO_WAIT_NS, HeadingBlend
from agent.odometry.pose_track import PoseTrack

RATE_HZ = 100
DT_S = 1.0 / RATE_HZ
T0_NS = 1_700_000_000_000_000_000
TURN_RAD_S = 0.3
RO_WALK = np.deg2rad(0.02)  # rad/√s, the simulated FC's
GYRO_WHITE = 0.002  # rad/s per sample at 100 Hz: 0.0115°/√s
WEIGHT, TIME_CONSTANT_S = 0.75, 10.0


def _flight(seconds: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stamps, true yaw, RO's poses (yaw bias + walk, a little tilt) and the body gyro."""
    rng = np.random.default_rng(seed)
    n = round(seconds * RATE_HZ)
    t_ns = T0_NS + np.arange(n, dtype=np.int64) * round(DT_S * 1e9)
    yaw = TURN_RAD_S * np.arange(n) * DT_S
    ro_error = np.cumsum(np.deg2rad(0.04) * DT_S + RO_WALK * np.sqrt(DT_S) * rng.normal(size=n))
    T = np.tile(np.eye(4), (n, 1, 1))
    tilt = Rotation.from_euler("xy", [0.002, -0.001]).as_matrix()
    T[:, :3, :3] = Rotation.from_euler("z", (yaw + ro_error)[:, None]).as_matrix() @ tilt
    T[:, :3, 3] = np.c_[np.cos(yaw), np.sin(yaw), np.full(n, 2.0)]
    gyro = tilt.T @ np.array([0.0, 0.0, TURN_RAD_S])  # the true body rate, tilt as RO's
    rates = gyro + np.array([1e-4, -2e-4, 5e-4]) + GYRO_WHITE * rng.normal(size=(n, 3))
    return t_ns, yaw, T, rates


def _blend(t_ns: np.ndarray, T: np.ndarray, rates: np.ndarray | None, weight: float = WEIGHT):
    ro, gyro = PoseTrack(), GyroTrack()
    ro.append(t_ns, T)
    if rates is not None:
        gyro.append(t_ns, rates)
    return HeadingBlend(ro, gyro, weight, TIME_CONSTANT_S)


def _yaw(T: np.ndarray) -> np.ndarray:
    return np.unwrap(Rotation.from_matrix(T[:, :3, :3]).as_euler("zyx")[:, 0])


def _bend_rad(error: np.ndarray) -> float:
    """Median over 1 s windows of the largest departure from the straight line between their
    ends: what a correction linear between knots cannot take out."""
    w = RATE_HZ
    out = [
        np.abs(error[k : k + w + 1] - np.linspace(error[k], error[k + w], w + 1)).max()
        for k in range(0, error.size - w, w)
    ]
    return float(np.median(out))


def test_the_heading_bends_half_as_much_within_a_sweep_as_ro_s() -> None:
    t_ns, yaw, T, rates = _flight(120.0)
    blend = _blend(t_ns, T, rates)
    blend.start(int(t_ns[0]))
    ro_bend = _bend_rad(_yaw(T) - yaw)
    blended_bend = _bend_rad(_yaw(blend.at(t_ns)) - yaw)
    # the two walks weighed by each other's variance: ~0.5 of RO's
    assert blended_bend < 0.65 * ro_bend
    # and the slow part stays RO's: the gyro's bias (0.03°/s) does not build up
    drift = (_yaw(blend.at(t_ns)) - _yaw(T))[-1]
    assert abs(drift) < WEIGHT * 5e-4 * TIME_CONSTANT_S * 1.5


def test_the_offset_is_zero_up_to_the_start_and_ro_s_motion_turns_with_it() -> None:
    """The position follows RO's steps turned by the offset: the velocity stays where RO has it
    in the body frame (a turned orientation over RO's positions would move the drone sideways
    in its own frame: 0.2 m APE instead of 0.07 m on a sprint without mapping)."""
    t_ns, _, T, rates = _flight(20.0)
    blend = _blend(t_ns, T, rates)
    blend.start(int(t_ns[500]))
    out, ro = blend.at(t_ns), blend.ro.at(t_ns)
    np.testing.assert_allclose(out[:501], ro[:501], atol=1e-12)
    assert np.abs(_yaw(out[501:]) - _yaw(ro[501:])).max() > 1e-5  # it does blend after
    body_step = np.einsum("nji,nj->ni", out[501:-1, :3, :3], np.diff(out[501:, :3, 3], axis=0))
    ro_step = np.einsum("nji,nj->ni", ro[501:-1, :3, :3], np.diff(ro[501:, :3, 3], axis=0))
    np.testing.assert_allclose(body_step, ro_step, atol=1e-6)
    assert np.abs(out[501:, :2, 3] - ro[501:, :2, 3]).max() > 1e-4  # so the positions move


@pytest.mark.parametrize("rates, weight", [(None, WEIGHT), ("gyro", 0.0)])
def test_without_a_gyro_or_with_weight_zero_it_is_ro(rates: str | None, weight: float) -> None:
    t_ns, _, T, gyro = _flight(10.0)
    blend = _blend(t_ns, T, gyro if rates else None, weight)
    blend.start(int(t_ns[0]))
    np.testing.assert_array_equal(blend.at(t_ns), blend.ro.at(t_ns))
    assert blend.covers(int(t_ns[-1]) + 10**9)


def test_fed_in_pieces_it_answers_as_fed_at_once() -> None:
    """Live, RO and the gyro come in separate messages; queries in between hold the offset."""
    t_ns, _, T, rates = _flight(15.0)
    whole = _blend(t_ns, T, rates)
    whole.start(int(t_ns[100]))
    ro, gyro = PoseTrack(), GyroTrack()
    pieces = HeadingBlend(ro, gyro, WEIGHT, TIME_CONSTANT_S)
    pieces.start(int(t_ns[100]))
    for a in range(0, t_ns.size, 37):
        ro.append(t_ns[a : a + 37], T[a : a + 37])
        pieces.at(t_ns[a : a + 37])  # the gyro for these not in yet
        gyro.append(t_ns[a : a + 37], rates[a : a + 37])
    np.testing.assert_allclose(pieces.at(t_ns), whole.at(t_ns), atol=1e-12)


def test_a_gyro_at_its_own_rate_and_stamps_integrates_the_same_turn() -> None:
    """A noiseless gyro at 250 Hz, stamps between RO's: the blend sees no difference to RO."""
    n = 1000
    t_ns = T0_NS + np.arange(n, dtype=np.int64) * 10_000_000
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.from_euler("z", TURN_RAD_S * np.arange(n)[:, None] * DT_S).as_matrix()
    t_gyro = T0_NS - 1_000_000 + np.arange(2600, dtype=np.int64) * 4_000_000
    ro, gyro = PoseTrack(), GyroTrack()
    ro.append(t_ns, T)
    gyro.append(t_gyro, np.tile([0.0, 0.0, TURN_RAD_S], (t_gyro.size, 1)))
    blend = HeadingBlend(ro, gyro, WEIGHT, TIME_CONSTANT_S)
    blend.start(int(t_ns[0]))
    np.testing.assert_allclose(_yaw(blend.at(t_ns)), _yaw(ro.at(t_ns)), atol=1e-7)


def test_over_a_gap_in_the_gyro_the_offset_holds() -> None:
    """2 s without the gyro, its last sample before them reading 1°/s too little: carried over
    the gap (held, or interpolated to the next sample), that rate would turn the heading away
    from RO's by 0.75 × 1°/s × 2 s."""
    t_ns, _, T, rates = _flight(20.0)
    keep = np.ones(t_ns.size, dtype=bool)
    keep[800:1000] = False
    error_rad_s = np.deg2rad(1.0)
    rates[799, 2] -= error_rad_s
    ro, gyro = PoseTrack(), GyroTrack()
    ro.append(t_ns, T)
    gyro.append(t_ns[keep], rates[keep])
    blend = HeadingBlend(ro, gyro, WEIGHT, TIME_CONSTANT_S)
    blend.start(int(t_ns[0]))
    offset = _yaw(blend.at(t_ns)) - _yaw(T)
    assert not blend.refused and np.all(np.isfinite(offset))
    step_if_integrated = WEIGHT * error_rad_s * DT_S
    assert np.abs(np.diff(offset[799:1000])).max() < 0.15 * step_if_integrated
    assert np.abs(np.diff(offset[1001:])).max() < 1e-3  # blending again after it


@pytest.mark.parametrize("garble", ["sign", "degrees"])
def test_a_gyro_in_another_convention_is_refused_before_it_is_used(
    garble: str, caplog: pytest.LogCaptureFixture
) -> None:
    t_ns, _, T, rates = _flight(10.0)
    blend = _blend(t_ns, T, -rates if garble == "sign" else np.degrees(rates))
    blend.start(int(t_ns[0]))
    np.testing.assert_allclose(blend.at(t_ns), blend.ro.at(t_ns), atol=1e-9)
    assert blend.refused and not blend.enabled and blend.covers(int(t_ns[-1]) + 10**9)
    assert "the gyro's turn disagrees with RO's" in caplog.text


def test_a_heading_jump_mid_flight_stops_the_blend_where_it_is() -> None:
    """The FC's heading jumps 2° (a magnetometer correction) after the first sweeps were
    blended: from there the offset holds, and what was blended before stays as it was."""
    t_ns, _, T, rates = _flight(30.0)
    jump = Rotation.from_euler("z", np.deg2rad(2.0)).as_matrix()
    T[2000:, :3, :3] = jump @ T[2000:, :3, :3]
    blend = _blend(t_ns, T, rates)
    blend.start(int(t_ns[0]))
    early = blend.at(t_ns[:1500])  # used by the sweeps before the jump
    later = blend.at(t_ns)
    assert blend.refused
    np.testing.assert_array_equal(later[:1500], early)
    offset = _yaw(later) - _yaw(blend.ro.at(t_ns))
    assert np.ptp(offset[2000:]) < 1e-8 and abs(offset[2000]) < np.deg2rad(0.1)


def test_sweeps_wait_for_the_gyro_but_not_for_a_lost_one() -> None:
    t_ns, _, T, rates = _flight(5.0)
    ro, gyro = PoseTrack(), GyroTrack()
    blend = HeadingBlend(ro, gyro, WEIGHT, TIME_CONSTANT_S)
    ro.append(t_ns[:230], T[:230])
    gyro.append(t_ns[:200], rates[:200])
    assert blend.covers(int(t_ns[150]))
    assert not blend.covers(int(t_ns[220]))  # RO is there, the gyro not yet
    lost_after = int(t_ns[199]) + GYRO_WAIT_NS
    more = t_ns <= lost_after + 10_000_000
    ro.append(t_ns[more], T[more])
    assert blend.covers(int(t_ns[220]))  # the gyro has been silent too long: go on without


def test_a_changing_turn_rate_is_integrated_without_lag() -> None:
    """A noiseless gyro while the yaw rate ramps up (a sprint's turn): integrated linearly
    between samples it agrees with RO's exact heading; holding each rate until the next sample
    would lag it by half a sample, 5 mrad after 2 s at 1 rad/s²."""
    n = 300
    t_s = np.arange(n) * DT_S
    yaw = 0.5 * np.minimum(t_s, 2.0) ** 2 + 2.0 * np.maximum(t_s - 2.0, 0.0)
    t_ns = T0_NS + np.arange(n, dtype=np.int64) * 10_000_000
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.from_euler("z", yaw[:, None]).as_matrix()
    rate = np.minimum(t_s, 2.0)
    ro, gyro = PoseTrack(), GyroTrack()
    ro.append(t_ns, T)
    gyro.append(t_ns, np.c_[np.zeros((n, 2)), rate])
    blend = HeadingBlend(ro, gyro, WEIGHT, TIME_CONSTANT_S)
    blend.start(int(t_ns[0]))
    offset = _yaw(blend.at(t_ns)) - _yaw(ro.at(t_ns))
    assert np.abs(offset).max() < 1e-4


def test_the_latest_transform_carries_ro_s_motion_over_with_the_offset_held() -> None:
    """What /tam/pose applies to RO samples newer than the last sweep: at the newest blended
    stamp the blended pose itself; after it, RO's motion turned by the offset held there."""
    t_ns, _, T, rates = _flight(12.0)
    blend = _blend(t_ns, T, rates)
    np.testing.assert_array_equal(blend.latest_transform, np.eye(4))  # not started
    blend.start(int(t_ns[0]))
    blend.at(t_ns[:800])
    G = blend.latest_transform
    last = blend.ro.at(t_ns[799:800])
    np.testing.assert_allclose(G @ last[0], blend.at(t_ns[799:800])[0], atol=1e-12)
    o = blend.latest_rad
    assert abs(o) > 1e-5
    Rz = Rotation.from_euler("z", o).as_matrix()
    np.testing.assert_allclose(G[:3, :3], Rz, atol=1e-12)  # a turn about the vertical only
    later = blend.ro.at(t_ns[900:901])[0]
    moved = blend.at(t_ns[799:800])[0, :3, 3] + Rz @ (later[:3, 3] - last[0, :3, 3])
    np.testing.assert_allclose((G @ later)[:3, 3], moved, atol=1e-9)
    np.testing.assert_allclose((G @ later)[:3, :3], Rz @ later[:3, :3], atol=1e-12)


def test_once_the_gyro_is_lost_the_offset_holds_and_ro_s_motion_turns_with_it() -> None:
    t_ns, _, T, rates = _flight(12.0)
    ro, gyro = PoseTrack(), GyroTrack()
    ro.append(t_ns, T)
    gyro.append(t_ns[:600], rates[:600])  # the IMU stops after 6 s, RO goes on
    blend = HeadingBlend(ro, gyro, WEIGHT, TIME_CONSTANT_S)
    blend.start(int(t_ns[0]))
    out = blend.at(t_ns)
    offset = _yaw(out) - _yaw(ro.at(t_ns))
    assert abs(offset[599]) > 1e-5 and np.ptp(offset[600:]) < 1e-8
    body_step = np.einsum("nji,nj->ni", out[600:-1, :3, :3], np.diff(out[600:, :3, 3], axis=0))
    ro_step = np.einsum("nji,nj->ni", T[600:-1, :3, :3], np.diff(T[600:, :3, 3], axis=0))
    np.testing.assert_allclose(body_step, ro_step, atol=1e-6)
