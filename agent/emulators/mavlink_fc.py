"""Flight-controller emulator: the simulator's RO as MAVLink 2 over UDP.

Sends each ``FcSample`` when the wall clock reaches its stamp as ODOMETRY (LOCAL_NED position,
BODY_FRD attitude/velocities, ``time_usec`` = the sample's epoch µs) and, optionally,
LOCAL_POSITION_NED + ATTITUDE (``time_boot_ms`` since the emulator started), plus a HEARTBEAT
at 1 Hz, to 127.0.0.1:14550 by default (where ``--fc udp:127.0.0.1:14550`` listens). Faults:
``stalled`` (nothing sent) and ``corrupt_fraction`` (a flipped payload byte: a bad CRC).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import socket
import threading
import time
from collections.abc import Iterable, Iterator

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from agent.drivers import mavlink_frames as frames
from agent.sim.runner import scenario_by_name
from agent.sim.samples import FcSample
from agent.sim.simulator import HangarSimulator
from agent.worker import Worker

logger = logging.getLogger(__name__)

DEFAULT_TARGET = ("127.0.0.1", 14550)
HEARTBEAT_PERIOD_S = 1.0
SYSTEM_ID, COMPONENT_ID = 1, 1
FOREVER_S = 1e9
_UNKNOWN_COVARIANCE = [float("nan")] + [0.0] * 20
"""MAVLink: NaN in the first element = covariance unknown."""


def simulator_fc_samples(simulator: HangarSimulator, duration_s: float) -> Iterator[FcSample]:
    """The simulator's RO samples (the lidar is not evaluated)."""
    for event in simulator.events(duration_s, include_scans=False):
        if isinstance(event, FcSample):
            yield event


class MavlinkFcEmulator(Worker):
    """Sends ``samples`` (in stamp order, epoch ns) to ``target`` in real time on a thread."""

    def __init__(
        self,
        samples: Iterable[FcSample],
        target: tuple[str, int] = DEFAULT_TARGET,
        *,
        attitude_messages: bool = False,
        odometry_messages: bool = True,
        seed: int = 0,
    ) -> None:
        self._samples, self.target = samples, target
        self._attitude, self._odometry = attitude_messages, odometry_messages
        self.stalled = False
        self.corrupt_fraction = 0.0
        self.sent = 0
        self._rng = np.random.default_rng(seed)
        self._mav = mavlink.MAVLink(None, SYSTEM_ID, COMPONENT_ID)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._boot_ns = time.time_ns()
        self._next_heartbeat_ns = 0
        self._init_worker("fc-emulator")

    def _after_stop(self) -> None:
        self._sock.close()

    def _run(self) -> None:
        for sample in self._samples:
            while not self._stop.is_set():
                self._heartbeat()
                delay_s = (sample.stamp_ns - time.time_ns()) / 1e9
                if delay_s <= 0:
                    break
                self._stop.wait(min(delay_s, HEARTBEAT_PERIOD_S))
            if self._stop.is_set():
                return
            for message in self.encode(sample):
                self._send(message)

    def _heartbeat(self) -> None:
        now = time.time_ns()
        if now < self._next_heartbeat_ns:
            return
        self._next_heartbeat_ns = now + round(HEARTBEAT_PERIOD_S * 1e9)
        self._send(self._mav.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, mavlink.MAV_STATE_ACTIVE
        ))  # fmt: skip

    def encode(self, sample: FcSample) -> list[mavlink.MAVLink_message]:
        """The MAVLink messages of one RO sample."""
        position, q_wxyz, v_frd, w_frd = frames.odometry_to_mavlink(
            sample.T_odom_base_ro, sample.linear_velocity_base, sample.angular_velocity_base
        )
        out: list[mavlink.MAVLink_message] = []
        if self._odometry:
            out.append(self._mav.odometry_encode(
                sample.stamp_ns // 1000, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
                *position.tolist(), q_wxyz.tolist(), *v_frd.tolist(), *w_frd.tolist(),
                _UNKNOWN_COVARIANCE, _UNKNOWN_COVARIANCE,
                estimator_type=mavlink.MAV_ESTIMATOR_TYPE_VIO,
            ))  # fmt: skip
        if self._attitude:
            R_ned_frd = frames.R_ned_frd_from_enu_flu(np.asarray(sample.T_odom_base_ro)[:3, :3])
            yaw, pitch, roll = frames.Rotation.from_matrix(R_ned_frd).as_euler("ZYX")
            boot_ms = (sample.stamp_ns - self._boot_ns) // 1_000_000
            v_ned = R_ned_frd @ v_frd
            out.append(self._mav.attitude_encode(boot_ms, roll, pitch, yaw, *w_frd.tolist()))
            out.append(self._mav.local_position_ned_encode(boot_ms, *position.tolist(), *v_ned))
        return out

    def _send(self, message: mavlink.MAVLink_message) -> None:
        if self.stalled:
            return
        data = bytearray(message.pack(self._mav))
        if self._rng.random() < self.corrupt_fraction:
            data[12] ^= 0x5A
        try:
            self._sock.sendto(bytes(data), self.target)
            self.sent += 1
        except OSError:
            logger.debug("fc emulator send failed", exc_info=True)


def main(argv: list[str] | None = None) -> int:
    """Send a scenario's RO until Ctrl-C: ``python -m agent.emulators.mavlink_fc``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="orbit")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--host", default=DEFAULT_TARGET[0])
    parser.add_argument("--port", type=int, default=DEFAULT_TARGET[1])
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    simulator = HangarSimulator(scenario_by_name(args.scenario), args.seed, time.time_ns())
    samples = simulator_fc_samples(simulator, FOREVER_S)
    with MavlinkFcEmulator(samples, (args.host, args.port)):
        logger.info("MAVLink FC (%s) → udp:%s:%d", args.scenario, args.host, args.port)
        with contextlib.suppress(KeyboardInterrupt):
            threading.Event().wait()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
