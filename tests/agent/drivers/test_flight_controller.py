"""NED/FRD ↔ ENU/FLU conversion, and the MAVLink odometry against the FC emulator over UDP."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from agent.drivers import mavlink_frames as frames
from agent.drivers.flight_controller import (
    FlightControllerError,
    open_flight_controller,
)
from agent.emulators.mavlink_fc import MavlinkFcEmulator, simulator_fc_samples
from agent.sim.samples import FcSample
from agent.sim.scenarios import SCENARIOS
from agent.sim.simulator import HangarSimulator
from shared import conversions, msgs
from tests.agent.drivers.fc_helpers import Recorder, free_udp_port, wait_for

START_NS = 200_000_000
"""The simulated flight starts this far ahead: the emulator is up before its first sample."""
ROLL_RAD, PITCH_RAD, YAW_RAD = np.deg2rad(25.0), np.deg2rad(-10.0), np.deg2rad(120.0)


def banked_yawed_pose() -> np.ndarray:
    """ENU/FLU pose banked right 25°, nose up 10°, heading 120° counter-clockwise from east."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("ZYX", [YAW_RAD, PITCH_RAD, ROLL_RAD]).as_matrix()
    T[:3, 3] = (3.0, -4.0, 2.5)
    return T


def test_axes_map_as_rep103_says() -> None:
    # North-east-down (1, 2, 3) is east 2, north 1, up −3; forward-right-down (1, 2, 3) is
    # forward 1, left −2, up −3.
    np.testing.assert_allclose(frames.ned_to_enu([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    np.testing.assert_allclose(frames.frd_to_flu([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    # Level, nose north: MAVLink identity attitude is ENU yaw +90°.
    R = frames.R_enu_flu_from_ned_frd(np.eye(3))
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(R @ [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], atol=1e-12)
    # A positive MAVLink roll dips the right wing, so the FLU y axis (left) rises.
    R_roll = frames.R_enu_flu_from_ned_frd(frames.R_ned_frd_from_euler(0.3, 0.0, 0.0))
    assert (R_roll @ [0.0, 1.0, 0.0])[2] > 0.2


@settings(max_examples=50, deadline=None)
@given(
    rotvec=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    xyz=st.lists(st.floats(-100.0, 100.0), min_size=3, max_size=3),
    v=st.lists(st.floats(-10.0, 10.0), min_size=6, max_size=6),
)
def test_mavlink_round_trip_is_identity(
    rotvec: list[float], xyz: list[float], v: list[float]
) -> None:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = xyz
    back, lin, ang = frames.odometry_from_mavlink(*frames.odometry_to_mavlink(T, v[:3], v[3:]))
    np.testing.assert_allclose(back, T, atol=1e-9)
    np.testing.assert_allclose(np.concatenate([lin, ang]), v, atol=1e-12)


def test_banked_yawed_attitude_matches_mavlink_euler() -> None:
    T = banked_yawed_pose()
    position, q_wxyz, _, _ = frames.odometry_to_mavlink(T, np.zeros(3), np.zeros(3))
    R_ned_frd = Rotation.from_quat(np.roll(q_wxyz, -1)).as_matrix()
    yaw, pitch, roll = Rotation.from_matrix(R_ned_frd).as_euler("ZYX")
    # ENU yaw 120° from east = heading 330° (−30°) from north; roll keeps its sense (right wing
    # down is positive about both x axes); nose up is negative about FLU y, positive about FRD y.
    assert yaw == pytest.approx(np.deg2rad(-30.0), abs=1e-9)
    assert roll == pytest.approx(ROLL_RAD, abs=1e-9)
    assert pitch == pytest.approx(np.deg2rad(10.0), abs=1e-9)
    np.testing.assert_allclose(position, [-4.0, 3.0, -2.5])


def _samples(start_ns: int, n: int) -> list[FcSample]:
    T = banked_yawed_pose()
    v_base, w_base = np.array([1.5, -0.4, 0.2]), np.array([0.05, -0.02, 0.3])
    out = []
    for k in range(n):
        Tk = T.copy()
        Tk[:3, 3] += 0.01 * k
        out.append(FcSample(start_ns + k * 10_000_000, Tk, v_base, w_base))
    return out


@pytest.mark.parametrize("odometry", [True, False], ids=["odometry", "local_position+attitude"])
def test_pose_through_emulator_mavlink_driver_is_the_simulators(odometry: bool) -> None:
    port = free_udp_port()
    recorder: Recorder[msgs.Odometry] = Recorder()
    source = open_flight_controller(f"udp:127.0.0.1:{port}", recorder).start()
    samples = _samples(time.time_ns() + 50_000_000, 50)
    emulator = MavlinkFcEmulator(
        samples, ("127.0.0.1", port), odometry_messages=odometry, attitude_messages=not odometry
    )
    with emulator:
        assert wait_for(lambda: len(recorder.messages) == len(samples), 3.0)
    health = source.health()
    source.close()
    assert health.state == "ok" and health.heartbeat_age_s < 2.0
    for sample, msg in zip(samples, recorder.messages, strict=True):
        T = conversions.pose_matrix(msg.pose.pose)
        np.testing.assert_allclose(T[:3, 3], sample.T_odom_base_ro[:3, 3], atol=1e-5)
        angle = Rotation.from_matrix(T[:3, :3].T @ sample.T_odom_base_ro[:3, :3]).magnitude()
        assert angle < 1e-6
        twist = msg.twist.twist
        lin = [twist.linear.x, twist.linear.y, twist.linear.z]
        ang = [twist.angular.x, twist.angular.y, twist.angular.z]
        np.testing.assert_allclose(lin, sample.linear_velocity_base, atol=1e-5)
        np.testing.assert_allclose(ang, sample.angular_velocity_base, atol=1e-6)
        assert msg.header.frame_id == "odom" and msg.child_frame_id == "base_link"
    if odometry:
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in recorder.messages]
        latency = np.array(stamps) - [s.stamp_ns for s in samples]
        assert np.abs(latency).max() < 20_000_000


def test_simulator_ro_at_100_hz_and_faults_counted() -> None:
    port = free_udp_port()
    recorder: Recorder[msgs.Odometry] = Recorder()
    source = open_flight_controller(f"udp:127.0.0.1:{port}", recorder).start()
    simulator = HangarSimulator(SCENARIOS["orbit"], seed=1, start_ns=time.time_ns() + START_NS)
    emulator = MavlinkFcEmulator(simulator_fc_samples(simulator, 60.0), ("127.0.0.1", port))
    with emulator:
        assert wait_for(lambda: len(recorder.messages) >= 200, 5.0)
        with recorder.lock:  # past the first 50, where the clock mapping finds its offset
            stamps = [m.header.stamp.to_ns() for m in recorder.messages[50:]]
        # RO at 100 Hz: 10 ms per message over the stamps received, in order.
        assert np.all(np.diff(stamps) > 0)
        assert (stamps[-1] - stamps[0]) / (len(stamps) - 1) == pytest.approx(1e7, rel=0.01)
        emulator.corrupt_fraction = 0.5
        assert wait_for(lambda: source.health().errors["bad_data"] >= 10, 2.0)
        emulator.corrupt_fraction = 0.0
        emulator.stalled = True
        assert wait_for(lambda: source.health().state == "no_data", 2.0)
        emulator.stalled = False
        assert wait_for(lambda: source.health().state == "ok", 2.0)
    source.close()
    assert source.health().state == "stopped"


@pytest.mark.parametrize(
    "spec", ["sim", "serial:/dev/ttyACM0", "udp:14550", "udp:host:port", "tcp:127.0.0.1:"]
)
def test_bad_specs_are_one_line_errors(spec: str) -> None:
    with pytest.raises(FlightControllerError, match="expected udp:HOST:PORT or tcp:HOST:PORT"):
        open_flight_controller(spec, Recorder[msgs.Odometry]())


def test_a_port_in_use_is_a_one_line_error() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        with pytest.raises(FlightControllerError, match="cannot listen"):
            open_flight_controller(f"udp:127.0.0.1:{port}", Recorder[msgs.Odometry]())
