"""Flight-controller emulator: the simulator's RO and IMU as MAVLink 2 over UDP.

Sends each ``FcSample`` when the wall clock reaches its stamp as ODOMETRY (LOCAL_NED position,
BODY_FRD attitude/velocities, ``time_usec`` = µs since the emulated boot, as PX4 stamps it, so
odometry and IMU share one clock as on a real autopilot) and, optionally,
LOCAL_POSITION_NED + ATTITUDE (``time_boot_ms`` since the emulated boot), plus a HEARTBEAT at
1 Hz, to 127.0.0.1:14550 by default (where ``--fc udp:127.0.0.1:14550`` listens).

Like PX4 and ArduPilot it streams the IMU only when asked: it reads the COMMAND_LONGs that come
back to its own socket (the driver answers to the address datagrams come from), answers
MAV_CMD_SET_MESSAGE_INTERVAL with a COMMAND_ACK, and then sends each ``ImuSample`` (the
simulator's FC attitude, gyro with bias and noise, specific force; 100 Hz) as HIGHRES_IMU
(``time_usec`` = µs since boot, as autopilots stamp it) or SCALED_IMU (mG, mrad/s), and ATTITUDE,
at the interval asked (never faster than the model's 100 Hz).

Faults, settable while it runs: ``stalled`` (nothing sent, nothing answered),
``corrupt_fraction`` (a flipped payload byte: a bad CRC), ``imu_stalled`` (the IMU messages
stop, odometry and ATTITUDE go on); at creation: ``imu_supported=False`` (an FC that streams no
IMU and answers MAV_RESULT_UNSUPPORTED) and ``highres_imu=False`` (SCALED_IMU only).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import select
import socket
import threading
import time
from collections import deque
from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from agent.drivers import mavlink_frames as frames
from agent.drivers.mavlink_imu import MILLI_G_M_S2, MILLIRAD
from agent.sim.runner import scenario_by_name
from agent.sim.samples import FcSample, ImuSample
from agent.sim.simulator import HangarSimulator
from agent.worker import Worker

logger = logging.getLogger(__name__)

FcEvent = FcSample | ImuSample
DEFAULT_TARGET = ("127.0.0.1", 14550)
HEARTBEAT_PERIOD_S = 1.0
POLL_S = 0.05
"""Longest wait between looks at the socket and at close()."""
SYSTEM_ID, COMPONENT_ID = 1, 1
FOREVER_S = 1e9
BOOTED_BEFORE_START_S = 60.0
"""The emulated FC booted this long before the emulator started (an FC powers up before its
companion computer), so boot-relative stamps of samples slightly in the past stay positive."""
DUE_TOLERANCE_NS = 1_000_000
"""A sample up to 1 ms before a stream's next due time is sent (100 Hz samples, 10 ms asked)."""
SENT_KEPT = 10_000
"""Records kept of IMU samples sent and commands answered (100 s of IMU at 100 Hz)."""
RECV_BYTES = 65536
_UNKNOWN_COVARIANCE = [float("nan")] + [0.0] * 20
"""MAVLink: NaN in the first element = covariance unknown."""
_ACCEL_GYRO_UPDATED = 0b111111
"""HIGHRES_IMU.fields_updated: bits 0–5, accelerometer and gyro x/y/z (no mag, baro, temp)."""
_INT16_MIN, _INT16_MAX = -32768, 32767
HIGHRES_IMU_ID = mavlink.MAVLINK_MSG_ID_HIGHRES_IMU
SCALED_IMU_ID = mavlink.MAVLINK_MSG_ID_SCALED_IMU
ATTITUDE_ID = mavlink.MAVLINK_MSG_ID_ATTITUDE


def simulator_fc_samples(
    simulator: HangarSimulator, duration_s: float, *, imu: bool = True
) -> Iterator[FcEvent]:
    """The simulator's RO samples and (``imu``) its IMU samples, in stamp order, from one run
    (the lidar is not evaluated)."""
    for event in simulator.events(duration_s, include_scans=False):
        if isinstance(event, FcSample) or (imu and isinstance(event, ImuSample)):
            yield event


def _int16(values: np.ndarray) -> list[int]:
    return [int(v) for v in np.clip(np.round(values), _INT16_MIN, _INT16_MAX)]


class MavlinkFcEmulator(Worker):
    """Sends ``samples`` (in stamp order, epoch ns) to ``target`` in real time on a thread."""

    def __init__(
        self,
        samples: Iterable[FcEvent],
        target: tuple[str, int] = DEFAULT_TARGET,
        *,
        attitude_messages: bool = False,
        odometry_messages: bool = True,
        imu_supported: bool = True,
        highres_imu: bool = True,
        seed: int = 0,
    ) -> None:
        self._samples, self.target = samples, target
        self._attitude, self._odometry = attitude_messages, odometry_messages
        self.stalled = False
        self.imu_stalled = False
        self.corrupt_fraction = 0.0
        self.sent = 0
        self.imu_sent: deque[ImuSample] = deque(maxlen=SENT_KEPT)
        """IMU samples sent as HIGHRES_IMU or SCALED_IMU, in order."""
        self.commands: deque[tuple[int, int, int]] = deque(maxlen=SENT_KEPT)
        """Each SET_MESSAGE_INTERVAL answered: (message id, interval µs, MAV_RESULT)."""
        self._streamable = {ATTITUDE_ID}
        if imu_supported:
            self._streamable.add(SCALED_IMU_ID)
            if highres_imu:
                self._streamable.add(HIGHRES_IMU_ID)
        self._intervals_ns: dict[int, int] = {}
        self._next_due_ns: dict[int, int] = {}
        self._rng = np.random.default_rng(seed)
        self._mav = mavlink.MAVLink(None, SYSTEM_ID, COMPONENT_ID)
        self._parser = self._new_parser()
        # Connected: sends go to the target, and only the target's datagrams (the driver's
        # answers from its listening address) are read; bound to the interface that routes there.
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.connect(target)
        except OSError:
            self._sock.close()
            raise
        self._sock.setblocking(False)
        self._boot_ns = time.time_ns() - round(BOOTED_BEFORE_START_S * 1e9)
        self._next_heartbeat_ns = 0
        self._init_worker("fc-emulator")

    @staticmethod
    def _new_parser() -> mavlink.MAVLink:
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        return parser

    def _after_stop(self) -> None:
        self._sock.close()

    def _run(self) -> None:
        for sample in self._samples:
            while not self._stop.is_set():
                self._heartbeat()
                self._serve_commands()
                delay_s = (sample.stamp_ns - time.time_ns()) / 1e9
                if delay_s <= 0:
                    break
                select.select([self._sock], [], [], min(delay_s, POLL_S))
            if self._stop.is_set():
                return
            messages = (
                self.encode(sample) if isinstance(sample, FcSample) else self.encode_imu(sample)
            )
            for message in messages:
                self._send(message)

    def _heartbeat(self) -> None:
        now = time.time_ns()
        if now < self._next_heartbeat_ns:
            return
        self._next_heartbeat_ns = now + round(HEARTBEAT_PERIOD_S * 1e9)
        self._send(self._mav.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, mavlink.MAV_STATE_ACTIVE
        ))  # fmt: skip

    def _boot_us(self, stamp_ns: int) -> int:
        return max(stamp_ns - self._boot_ns, 0) // 1000

    def encode(self, sample: FcSample) -> list[mavlink.MAVLink_message]:
        """The MAVLink messages of one RO sample."""
        position, q_wxyz, v_frd, w_frd = frames.odometry_to_mavlink(
            sample.T_odom_base_ro, sample.linear_velocity_base, sample.angular_velocity_base
        )
        out: list[mavlink.MAVLink_message] = []
        if self._odometry:
            out.append(self._mav.odometry_encode(
                self._boot_us(sample.stamp_ns),
                mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
                *position.tolist(), q_wxyz.tolist(), *v_frd.tolist(), *w_frd.tolist(),
                _UNKNOWN_COVARIANCE, _UNKNOWN_COVARIANCE,
                estimator_type=mavlink.MAV_ESTIMATOR_TYPE_VIO,
            ))  # fmt: skip
        if self._attitude:
            R_ned_frd = frames.R_ned_frd_from_enu_flu(np.asarray(sample.T_odom_base_ro)[:3, :3])
            roll, pitch, yaw = frames.euler_from_R_ned_frd(R_ned_frd)
            boot_ms = self._boot_us(sample.stamp_ns) // 1000
            v_ned = R_ned_frd @ v_frd
            out.append(self._mav.attitude_encode(boot_ms, roll, pitch, yaw, *w_frd.tolist()))
            out.append(self._mav.local_position_ned_encode(boot_ms, *position.tolist(), *v_ned))
        return out

    def encode_imu(self, sample: ImuSample) -> list[mavlink.MAVLink_message]:
        """The messages one IMU sample is due for: ATTITUDE, HIGHRES_IMU, SCALED_IMU, each if
        asked for and its interval has passed since it was last sent."""
        R_ned_frd, gyro_frd, accel_frd = frames.imu_to_mavlink(
            sample.R_odom_base, sample.angular_velocity_base, sample.linear_acceleration_base
        )
        boot_us = self._boot_us(sample.stamp_ns)
        out: list[mavlink.MAVLink_message] = []
        # ATTITUDE first: a receiver that pairs each IMU sample with the latest ATTITUDE then
        # gets the sample's own (a real FC's order is its scheduler's).
        if not self._attitude and self._due(ATTITUDE_ID, sample.stamp_ns):
            roll, pitch, yaw = frames.euler_from_R_ned_frd(R_ned_frd)
            out.append(
                self._mav.attitude_encode(boot_us // 1000, roll, pitch, yaw, *gyro_frd.tolist())
            )
        imu = False
        if not self.imu_stalled and self._due(HIGHRES_IMU_ID, sample.stamp_ns):
            out.append(self._mav.highres_imu_encode(
                boot_us, *accel_frd.tolist(), *gyro_frd.tolist(), 0.0, 0.0, 0.0,
                0.0, 0.0, 0.0, 0.0, _ACCEL_GYRO_UPDATED,
            ))  # fmt: skip
            imu = True
        if not self.imu_stalled and self._due(SCALED_IMU_ID, sample.stamp_ns):
            milli_g = _int16(accel_frd / MILLI_G_M_S2)
            milli_rad_s = _int16(gyro_frd / MILLIRAD)
            out.append(self._mav.scaled_imu_encode(
                boot_us // 1000, *milli_g, *milli_rad_s, 0, 0, 0
            ))  # fmt: skip
            imu = True
        if imu:
            self.imu_sent.append(sample)
        return out

    def _due(self, message_id: int, stamp_ns: int) -> bool:
        interval_ns = self._intervals_ns.get(message_id)
        if interval_ns is None:
            return False
        if stamp_ns < self._next_due_ns.get(message_id, 0) - DUE_TOLERANCE_NS:
            return False
        self._next_due_ns[message_id] = stamp_ns + interval_ns
        return True

    def _serve_commands(self) -> None:
        while True:
            try:
                data = self._sock.recv(RECV_BYTES)
            except BlockingIOError:
                return
            except OSError:  # ICMP port unreachable while nobody listens at the target
                return
            for message in self._parser.parse_buffer(data) or []:
                if message.get_type() == "COMMAND_LONG":
                    self._command(message)
            if self._parser.buf_len():
                self._parser = self._new_parser()

    def _command(self, m: Any) -> None:
        if m.target_system not in (0, SYSTEM_ID) or m.target_component not in (0, COMPONENT_ID):
            return
        result = mavlink.MAV_RESULT_UNSUPPORTED
        if m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(m.param1, m.param2)
        self._send(self._mav.command_ack_encode(
            m.command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()
        ))  # fmt: skip

    def _set_interval(self, param1: float, param2: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: param1 message id, param2 interval µs (−1 off, 0
        default = the model's rate)."""
        if not (math.isfinite(param1) and math.isfinite(param2)):
            return int(mavlink.MAV_RESULT_DENIED)
        message_id, interval_us = int(param1), int(param2)
        if message_id not in self._streamable:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        elif interval_us == -1:
            self._intervals_ns.pop(message_id, None)
            result = mavlink.MAV_RESULT_ACCEPTED
        elif interval_us >= 0:
            self._intervals_ns[message_id] = interval_us * 1000
            result = mavlink.MAV_RESULT_ACCEPTED
        else:
            result = mavlink.MAV_RESULT_DENIED
        self.commands.append((message_id, interval_us, int(result)))
        return int(result)

    def _send(self, message: mavlink.MAVLink_message) -> None:
        if self.stalled:
            return
        data = bytearray(message.pack(self._mav))
        if self._rng.random() < self.corrupt_fraction:
            data[12] ^= 0x5A
        try:
            self._sock.send(bytes(data))
            self.sent += 1
        except OSError:
            logger.debug("fc emulator send failed", exc_info=True)


def main(argv: list[str] | None = None) -> int:
    """Send a scenario's RO and IMU until Ctrl-C: ``python -m agent.emulators.mavlink_fc``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="orbit")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--host", default=DEFAULT_TARGET[0])
    parser.add_argument("--port", type=int, default=DEFAULT_TARGET[1])
    parser.add_argument("--no-imu", action="store_true", help="an FC that streams no IMU")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    simulator = HangarSimulator(scenario_by_name(args.scenario), args.seed, time.time_ns())
    samples = simulator_fc_samples(simulator, FOREVER_S)
    with MavlinkFcEmulator(samples, (args.host, args.port), imu_supported=not args.no_imu):
        logger.info("MAVLink FC (%s) → udp:%s:%d", args.scenario, args.host, args.port)
        with contextlib.suppress(KeyboardInterrupt):
            threading.Event().wait()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
