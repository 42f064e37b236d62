"""Flight-controller odometry (RO) for ``/fc/odometry``, from the simulator or MAVLink.

:func:`open_flight_controller` picks the source from the ``--fc`` value: ``sim`` (the hangar
simulator's RO paced on the wall clock) or ``udp:HOST:PORT`` (listen for MAVLink datagrams, as
QGroundControl does on 14550) / ``tcp:HOST:PORT`` (connect, reconnect with backoff). MAVLink
(pymavlink's v2 ``common`` dialect) provides ODOMETRY (preferred: LOCAL_NED / BODY_FRD) or
LOCAL_POSITION_NED + ATTITUDE; both become ``nav_msgs/Odometry`` ``odom`` → ``base_link`` in
ENU/FLU via :mod:`agent.drivers.mavlink_frames`. FC times are mapped to the host clock by the
smallest observed delay (tracking slow drift; a jump, e.g. an FC reboot, resets it).
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from agent.drivers import mavlink_frames as frames
from agent.sim.samples import FcSample
from agent.sim.simulator import HangarSimulator
from agent.worker import Worker
from shared import conversions, msgs
from shared.errors import TamError

logger = logging.getLogger(__name__)

OdometrySink = Callable[[msgs.Odometry], None]
RECV_TIMEOUT_S = 0.2
RECV_BYTES = 65536
STALE_AFTER_S = 0.5
RATE_WINDOW_S = 1.0
ODOMETRY_PREFERRED_FOR_S = 1.0
"""While ODOMETRY arrived this recently, LOCAL_POSITION_NED + ATTITUDE are ignored."""
CLOCK_DRIFT_NS_PER_MESSAGE = 1_000
"""The host−FC offset may grow this much per message (100 ppm at 100 Hz)."""
CLOCK_RESET_NS = 1_000_000_000
BACKOFF_MIN_S = 0.1
BACKOFF_MAX_S = 2.0
NS_PER_US = 1_000
NS_PER_MS = 1_000_000


class FlightControllerError(TamError):
    """A bad ``--fc`` value."""


@dataclass(frozen=True)
class FcHealth:
    """What the status panel shows for the flight controller."""

    state: str
    """ok | waiting | no_data | stopped"""
    rate_hz: float
    errors: dict[str, int]
    last_message_age_s: float
    heartbeat_age_s: float


class FlightControllerSource(Protocol):
    """One interface for every ``--fc``: odometry messages go to the sink given at creation."""

    def start(self) -> FlightControllerSource: ...

    def close(self) -> None: ...

    def health(self) -> FcHealth: ...


class _Monitor:
    """Rates, ages and counters shared by both sources."""

    def __init__(self, sink: OdometrySink) -> None:
        self._sink = sink
        self.lock = threading.Lock()
        self.errors: dict[str, int] = dict.fromkeys(
            ("bad_data", "unsupported_frame", "disconnect"), 0
        )
        self._stamps: list[int] = []
        self.last_ns = 0
        self.heartbeat_ns = 0
        self.stopped = False

    def emit(self, msg: msgs.Odometry) -> None:
        now = time.time_ns()
        with self.lock:
            self.last_ns = now
            self._stamps.append(now)
            if len(self._stamps) > 1000:
                del self._stamps[:500]
        try:
            self._sink(msg)
        except Exception:
            logger.exception("odometry sink failed")

    def count(self, kind: str) -> None:
        with self.lock:
            self.errors[kind] += 1

    def health(self) -> FcHealth:
        now = time.time_ns()
        with self.lock:
            rate = sum(1 for s in self._stamps if now - s < RATE_WINDOW_S * 1e9) / RATE_WINDOW_S
            age = (now - self.last_ns) / 1e9 if self.last_ns else float("inf")
            hb_age = (now - self.heartbeat_ns) / 1e9 if self.heartbeat_ns else float("inf")
            if self.stopped:
                state = "stopped"
            elif not self.last_ns:
                state = "waiting"
            else:
                state = "ok" if age <= STALE_AFTER_S else "no_data"
            return FcHealth(state, rate, dict(self.errors), age, hb_age)


class SimFlightController(Worker):
    """The simulator's RO (``FcSample``) released when the wall clock reaches each stamp."""

    def __init__(self, simulator: HangarSimulator, sink: OdometrySink, duration_s: float) -> None:
        self._simulator, self._duration_s = simulator, duration_s
        self._monitor = _Monitor(sink)
        self._init_worker("fc-sim")

    def _after_stop(self) -> None:
        self._monitor.stopped = True

    def health(self) -> FcHealth:
        return self._monitor.health()

    def _run(self) -> None:
        for event in self._simulator.events(self._duration_s, include_scans=False):
            if not isinstance(event, FcSample):
                continue
            delay_s = (event.stamp_ns - time.time_ns()) / 1e9
            if self._stop.wait(max(delay_s, 0.0)):
                return
            self._monitor.emit(
                conversions.odometry_msg(event.stamp_ns, event.T_odom_base_ro,
                                         event.linear_velocity_base, event.angular_velocity_base)
            )  # fmt: skip


class FcClock:
    """Maps FC timestamps (ns, any epoch) to host epoch ns by the minimum observed delay."""

    def __init__(self) -> None:
        self._offset_ns: int | None = None

    def host_ns(self, fc_ns: int, received_ns: int) -> int:
        delay = received_ns - fc_ns
        offset = self._offset_ns
        if offset is None or abs(delay - offset) > CLOCK_RESET_NS:
            offset = delay
        else:
            offset = min(delay, offset + CLOCK_DRIFT_NS_PER_MESSAGE)
        self._offset_ns = offset
        return fc_ns + offset


class MavlinkFlightController(Worker):
    """Reads MAVLink from UDP (listening) or TCP (connecting) on one thread."""

    def __init__(self, transport: str, host: str, port: int, sink: OdometrySink) -> None:
        self.transport, self.address = transport, (host, port)
        self._monitor = _Monitor(sink)
        self._clock = FcClock()
        self._mav = mavlink.MAVLink(None)
        self._mav.robust_parsing = True
        self._attitude: Any = None
        self._odometry_ns = 0
        self._init_worker("fc-mavlink")
        self._sock: socket.socket | None = None
        if transport == "udp":  # bind now, so datagrams sent right after start() are kept
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._sock.bind(self.address)
            self._sock.settimeout(RECV_TIMEOUT_S)

    def _after_stop(self) -> None:
        if self._sock is not None:
            self._sock.close()
        self._monitor.stopped = True

    def health(self) -> FcHealth:
        return self._monitor.health()

    def _run(self) -> None:
        backoff = BACKOFF_MIN_S
        while not self._stop.is_set():
            try:
                if self._sock is None:
                    self._sock = socket.create_connection(self.address, timeout=RECV_TIMEOUT_S)
                    self._mav = mavlink.MAVLink(None)
                    self._mav.robust_parsing = True
                    backoff = BACKOFF_MIN_S
                self._receive(self._sock)
            except OSError as exc:
                logger.warning("flight controller %s:%s:%d: %s", self.transport, *self.address, exc)
                self._monitor.count("disconnect")
                if self.transport == "tcp" and self._sock is not None:
                    self._sock.close()
                    self._sock = None
                self._stop.wait(backoff)
                backoff = min(2.0 * backoff, BACKOFF_MAX_S)

    def _receive(self, sock: socket.socket) -> None:
        while not self._stop.is_set():
            try:
                data = sock.recv(RECV_BYTES)
            except TimeoutError:
                continue
            if not data and self.transport == "tcp":
                raise ConnectionResetError("flight controller closed the connection")
            received_ns = time.time_ns()
            for message in self._mav.parse_buffer(data) or []:
                self._handle(message, received_ns)

    def _handle(self, m: Any, received_ns: int) -> None:
        kind = m.get_type()
        if kind == "BAD_DATA":
            self._monitor.count("bad_data")
        elif kind == "HEARTBEAT":
            with self._monitor.lock:
                self._monitor.heartbeat_ns = received_ns
        elif kind == "ODOMETRY":
            if (m.frame_id, m.child_frame_id) != (
                mavlink.MAV_FRAME_LOCAL_NED,
                mavlink.MAV_FRAME_BODY_FRD,
            ):
                self._monitor.count("unsupported_frame")
                return
            self._odometry_ns = received_ns
            T, v, w = frames.odometry_from_mavlink(
                (m.x, m.y, m.z), m.q, (m.vx, m.vy, m.vz), (m.rollspeed, m.pitchspeed, m.yawspeed)
            )
            stamp = self._clock.host_ns(m.time_usec * NS_PER_US, received_ns)
            self._monitor.emit(conversions.odometry_msg(stamp, T, v, w))
        elif kind == "ATTITUDE":
            self._attitude = m
        elif kind == "LOCAL_POSITION_NED" and self._attitude is not None:
            if received_ns - self._odometry_ns < ODOMETRY_PREFERRED_FOR_S * 1e9:
                return
            a = self._attitude
            R_ned_frd = frames.R_ned_frd_from_euler(a.roll, a.pitch, a.yaw)
            v_frd = R_ned_frd.T @ np.array([m.vx, m.vy, m.vz])
            T_odom_base = np.eye(4)
            T_odom_base[:3, :3] = frames.R_enu_flu_from_ned_frd(R_ned_frd)
            T_odom_base[:3, 3] = frames.ned_to_enu((m.x, m.y, m.z))
            w_flu = frames.frd_to_flu((a.rollspeed, a.pitchspeed, a.yawspeed))
            stamp = self._clock.host_ns(m.time_boot_ms * NS_PER_MS, received_ns)
            self._monitor.emit(
                conversions.odometry_msg(stamp, T_odom_base, frames.frd_to_flu(v_frd), w_flu)
            )


def open_flight_controller(
    spec: str,
    sink: OdometrySink,
    *,
    simulator: HangarSimulator | None = None,
    duration_s: float = 1e9,
) -> FlightControllerSource:
    """The ``--fc`` source: ``sim`` (needs ``simulator``), ``udp:HOST:PORT``, ``tcp:HOST:PORT``."""
    if spec == "sim":
        if simulator is None:
            raise FlightControllerError("--fc sim needs the simulator")
        return SimFlightController(simulator, sink, duration_s)
    transport, _, rest = spec.partition(":")
    host, _, port = rest.rpartition(":")
    if transport not in ("udp", "tcp") or not host or not port.isdigit():
        raise FlightControllerError(f"--fc {spec!r}: expected sim, udp:HOST:PORT or tcp:HOST:PORT")
    return MavlinkFlightController(transport, host, int(port), sink)
