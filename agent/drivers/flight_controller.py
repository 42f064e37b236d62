"""The flight controller over MAVLink: its odometry (RO) for ``/fc/odometry``, its IMU for
``/imu/data``.

Interface::

    source = open_flight_controller(spec, odometry_sink, imu_sink=None, *, imu_noise=None)
    source.start()            # the reading thread; returns the source
    source.health()           # FcHealth (agent.drivers.mavlink_health), any thread
    source.close()            # stops the thread, releases the socket

``spec`` is ``udp:HOST:PORT`` (bind there and listen for datagrams, as QGroundControl does on
14550) or ``tcp:HOST:PORT`` (connect; reconnect with backoff). ``odometry_sink`` receives
``nav_msgs/Odometry`` ``odom`` → ``base_link`` (ENU/FLU) from ODOMETRY (LOCAL_NED / BODY_FRD,
preferred) or LOCAL_POSITION_NED + ATTITUDE. ``imu_sink`` receives ``sensor_msgs/Imu`` in
``base_link``: FLU gyro (rad/s) and specific force (m/s²) from HIGHRES_IMU, or from SCALED_IMU
when the FC sends that and no HIGHRES_IMU; the orientation of the latest ATTITUDE (so up to one
ATTITUDE period older than the sample); covariances as :mod:`agent.drivers.mavlink_imu` says.
Without an ``imu_sink`` the IMU is still asked for and its health shown, its samples dropped.
Sinks run on the reading thread; one that raises is logged and the driver goes on.

The FC is the first autopilot whose HEARTBEAT is heard (its system and component id); from
then on, messages of other systems on the link (a second vehicle, a ground station) are
ignored. The driver asks it with MAV_CMD_SET_MESSAGE_INTERVAL for HIGHRES_IMU and ATTITUDE at
100 Hz — over UDP to the address its heartbeats come from, over TCP on the connection — again
every 2 s while the IMU does not flow, and for SCALED_IMU too if HIGHRES_IMU is refused
(:mod:`agent.drivers.mavlink_requests`). The answers are logged and kept in the health; the
IMU's state there (ok | waiting | no_data | unsupported | stopped) is its own, apart from the
odometry's (:class:`~agent.drivers.mavlink_health.FcHealth`).

FC stamps are mapped to the host clock by the smallest observed delay, one mapping per FC time
base (:mod:`agent.drivers.mavlink_clock`). Frames: :mod:`agent.drivers.mavlink_frames`.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from agent.drivers import mavlink_frames as frames
from agent.drivers.mavlink_clock import FcClock, FcClocks
from agent.drivers.mavlink_health import ERROR_KINDS, FcHealth, FcMonitor
from agent.drivers.mavlink_imu import (
    HIGHRES_IMU,
    IMU_INTERVAL_US,
    IMU_MESSAGE_IDS,
    SCALED_IMU,
    ImuNoise,
    ImuReading,
    imu_message,
    reading_from_highres,
    reading_from_scaled,
)
from agent.drivers.mavlink_requests import (
    MessageIntervalRequests,
    message_name,
    refused,
    result_name,
)
from agent.worker import Worker
from shared import conversions, msgs
from shared.errors import TamError

__all__ = [
    "ERROR_KINDS",
    "FcClock",
    "FcHealth",
    "FlightControllerError",
    "FlightControllerSource",
    "ImuNoise",
    "MavlinkFlightController",
    "open_flight_controller",
]

logger = logging.getLogger(__name__)

OdometrySink = Callable[[msgs.Odometry], None]
ImuSink = Callable[[msgs.Imu], None]
RECV_TIMEOUT_S = 0.2
"""The reading thread wakes at least this often to send due requests and notice close()."""
RECV_BYTES = 65536
ODOMETRY_PREFERRED_FOR_S = 1.0
"""While ODOMETRY arrived this recently, LOCAL_POSITION_NED + ATTITUDE are ignored."""
HIGHRES_PREFERRED_FOR_S = 1.0
"""While HIGHRES_IMU arrived this recently, SCALED_IMU is ignored."""
ATTITUDE_STALE_AFTER_S = 0.5
"""An IMU sample takes its orientation from an ATTITUDE at most this old, else it has none."""
BACKOFF_MIN_S = 0.1
BACKOFF_MAX_S = 2.0
COMPONENT_ID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
"""We speak as the vehicle's onboard computer: the FC's system id, component 191."""
NS_PER_S = 1_000_000_000
NS_PER_US = 1_000
NS_PER_MS = 1_000_000
REQUESTED = (mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, mavlink.MAVLINK_MSG_ID_ATTITUDE)


class FlightControllerError(TamError):
    """A bad ``--fc`` value."""


class FlightControllerSource(Protocol):
    """What :func:`open_flight_controller` returns: messages go to the sinks given at creation."""

    def start(self) -> FlightControllerSource: ...

    def close(self) -> None: ...

    def health(self) -> FcHealth: ...


def _drop(_msg: msgs.Imu) -> None:
    """The IMU sink when nobody wants the samples."""


def _parser() -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True  # bad bytes become BAD_DATA messages, never exceptions
    return mav


class MavlinkFlightController(Worker):
    """Reads MAVLink from UDP (listening) or TCP (connecting) on one thread; asks for the IMU."""

    def __init__(
        self,
        transport: str,
        host: str,
        port: int,
        odometry_sink: OdometrySink,
        imu_sink: ImuSink | None = None,
        *,
        imu_noise: ImuNoise | None = None,
    ) -> None:
        self.transport, self.address = transport, (host, port)
        self._odometry_sink = odometry_sink
        self._imu_sink = imu_sink if imu_sink is not None else _drop
        self._imu_noise = imu_noise if imu_noise is not None else ImuNoise()
        self._monitor = FcMonitor()
        self._clocks = FcClocks()
        self._parser = _parser()
        self._sender = mavlink.MAVLink(None, 0, COMPONENT_ID)
        self._fc: tuple[int, int] | None = None
        self._peer: Any = None
        self._requests = MessageIntervalRequests(REQUESTED, IMU_INTERVAL_US)
        self._logged_answers: dict[str, int | None] = {}
        self._attitude: Any = None
        self._q_enu_flu: tuple[float, ...] | None = None
        self._attitude_ns = self._odometry_ns = self._highres_ns = 0
        self._imu_instance: int | None = None
        self._init_worker("fc-mavlink")
        self._sock: socket.socket | None = None
        if transport == "udp":  # bind now, so datagrams sent right after start() are kept
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.bind(self.address)
            except OSError:
                sock.close()
                raise
            sock.settimeout(RECV_TIMEOUT_S)
            self._sock = sock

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
                    self._parser = _parser()
                    self._requests.reset()
                    backoff = BACKOFF_MIN_S
                self._receive(self._sock)
            except OSError as exc:
                if self._stop.is_set():
                    return
                logger.warning("flight controller %s:%s:%d: %s", self.transport, *self.address, exc)
                self._monitor.count("disconnect")
                if self.transport == "tcp" and self._sock is not None:
                    self._sock.close()
                    self._sock = None
                self._stop.wait(backoff)
                backoff = min(2.0 * backoff, BACKOFF_MAX_S)

    def _receive(self, sock: socket.socket) -> None:
        udp = self.transport == "udp"
        while not self._stop.is_set():
            data: bytes | None = None
            address: Any = None
            with contextlib.suppress(TimeoutError):
                data, address = sock.recvfrom(RECV_BYTES) if udp else (sock.recv(RECV_BYTES), None)
            now = time.time_ns()
            if data is not None:
                if not data and not udp:
                    raise ConnectionResetError("flight controller closed the connection")
                self._datagram(data, address, now)
            self._send_due_request(sock, now)

    def _datagram(self, data: bytes, address: Any, now: int) -> None:
        messages = self._parser.parse_buffer(data) or []
        if self.transport == "udp" and self._parser.buf_len():
            # A MAVLink frame never spans datagrams: a partial one left over is garbage, and
            # must not swallow the start of the next datagram.
            self._monitor.count("bad_data")
            self._parser = _parser()
        for message in messages:
            kind = message.get_type()
            if kind == "BAD_DATA":
                self._monitor.count("bad_data")
                continue
            if kind == "HEARTBEAT" and self._heartbeat(message, now):
                self._peer = address  # where the FC speaks from is where it listens
                continue
            if self._fc is not None and message.get_srcSystem() != self._fc[0]:
                continue  # another vehicle or a ground station on the same link
            try:
                self._handle(message, now)
            except (ValueError, ArithmeticError):
                logger.debug("bad %s from the flight controller", message.get_type(), exc_info=True)
                self._monitor.count("bad_value")

    def _handle(self, m: Any, now: int) -> None:
        kind = m.get_type()
        if kind == "HIGHRES_IMU":
            if self._imu_instance is None:
                self._imu_instance = m.id
            if m.id == self._imu_instance:
                self._highres_ns = now
                self._publish_imu(reading_from_highres(m), now)
        elif kind == "SCALED_IMU":
            if now - self._highres_ns >= HIGHRES_PREFERRED_FOR_S * NS_PER_S:
                self._publish_imu(reading_from_scaled(m), now)
        elif kind == "ATTITUDE":
            self._on_attitude(m, now)
        elif kind == "COMMAND_ACK":
            self._on_ack(m, now)
        elif kind == "ODOMETRY":
            self._on_odometry(m, now)
        elif kind == "LOCAL_POSITION_NED":
            self._on_local_position(m, now)

    def _heartbeat(self, m: Any, now: int) -> bool:
        """Whether this HEARTBEAT is the flight controller's (the first autopilot heard)."""
        if m.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            return False  # a ground station, a camera, another companion: not the FC
        source = (m.get_srcSystem(), m.get_srcComponent())
        if self._fc is None:
            self._fc = source
            self._sender.srcSystem = source[0]
            logger.info("flight controller heard: system %d, component %d", *source)
        if source != self._fc:
            return False
        self._monitor.heartbeat(now)
        return True

    def _on_attitude(self, m: Any, now: int) -> None:
        angles = (m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed)
        if not np.all(np.isfinite(angles)):
            raise ValueError("ATTITUDE with non-finite values")
        self._attitude, self._attitude_ns = m, now
        self._q_enu_flu = frames.q_enu_flu_from_euler(m.roll, m.pitch, m.yaw)

    def _publish_imu(self, reading: ImuReading | None, now: int) -> None:
        if reading is None:
            raise ValueError("IMU sample with non-finite values")
        fresh = now - self._attitude_ns <= ATTITUDE_STALE_AFTER_S * NS_PER_S
        q_enu_flu = self._q_enu_flu if fresh else None
        stamp = self._clocks.host_ns(reading.fc_ns, now)
        msg = imu_message(stamp, reading, q_enu_flu, self._imu_noise)
        self._monitor.imu(now, reading.source)
        try:
            self._imu_sink(msg)
        except Exception:
            logger.exception("IMU sink failed")

    def _emit_odometry(self, msg: msgs.Odometry, now: int) -> None:
        self._monitor.odometry(now)
        try:
            self._odometry_sink(msg)
        except Exception:
            logger.exception("odometry sink failed")

    def _on_odometry(self, m: Any, now: int) -> None:
        if (m.frame_id, m.child_frame_id) != (
            mavlink.MAV_FRAME_LOCAL_NED,
            mavlink.MAV_FRAME_BODY_FRD,
        ):
            self._monitor.count("unsupported_frame")
            return
        values = (m.x, m.y, m.z, *m.q, m.vx, m.vy, m.vz, m.rollspeed, m.pitchspeed, m.yawspeed)
        if not np.all(np.isfinite(values)):
            raise ValueError("ODOMETRY with non-finite values")
        self._odometry_ns = now
        T, v, w = frames.odometry_from_mavlink(
            (m.x, m.y, m.z), m.q, (m.vx, m.vy, m.vz), (m.rollspeed, m.pitchspeed, m.yawspeed)
        )
        stamp = self._clocks.host_ns(m.time_usec * NS_PER_US, now)
        self._emit_odometry(conversions.odometry_msg(stamp, T, v, w), now)

    def _on_local_position(self, m: Any, now: int) -> None:
        a = self._attitude
        if a is None or now - self._odometry_ns < ODOMETRY_PREFERRED_FOR_S * NS_PER_S:
            return
        R_ned_frd = frames.R_ned_frd_from_euler(a.roll, a.pitch, a.yaw)
        values = (m.x, m.y, m.z, m.vx, m.vy, m.vz)
        if not np.all(np.isfinite(values)):
            raise ValueError("LOCAL_POSITION_NED with non-finite values")
        v_frd = R_ned_frd.T @ np.array([m.vx, m.vy, m.vz])
        T_odom_base = np.eye(4)
        T_odom_base[:3, :3] = frames.R_enu_flu_from_ned_frd(R_ned_frd)
        T_odom_base[:3, 3] = frames.ned_to_enu((m.x, m.y, m.z))
        w_flu = frames.frd_to_flu((a.rollspeed, a.pitchspeed, a.yawspeed))
        stamp = self._clocks.host_ns(m.time_boot_ms * NS_PER_MS, now)
        msg = conversions.odometry_msg(stamp, T_odom_base, frames.frd_to_flu(v_frd), w_flu)
        self._emit_odometry(msg, now)

    # --- asking for the IMU -----------------------------------------------------------------

    def _on_ack(self, m: Any, now: int) -> None:
        if m.command != mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return
        if m.target_system not in (0, self._sender.srcSystem):
            return  # an answer to another component on the link
        if m.target_component not in (0, COMPONENT_ID):
            return
        message_id = self._requests.on_ack(m.result, now)
        if message_id is None:
            return
        if refused(m.result) and message_id == IMU_MESSAGE_IDS[HIGHRES_IMU]:
            self._requests.add(IMU_MESSAGE_IDS[SCALED_IMU])
        self._publish_requests()

    def _publish_requests(self) -> None:
        """Log what changed in the FC's answers and hand them to the health."""
        if not self._requests.changed:
            return
        self._requests.changed = False
        answers = {message_name(i): r for i, r in self._requests.results.items()}
        for name, result in answers.items():
            if self._logged_answers.get(name, -1) == result:
                continue
            self._logged_answers[name] = result
            level = logging.WARNING if refused(result) or result is None else logging.INFO
            logger.log(level, "flight controller: %s at %.0f Hz: %s", name,
                       1e6 / self._requests.interval_us, result_name(result))  # fmt: skip
        imu_answers = [r for n, r in answers.items() if n in IMU_MESSAGE_IDS]
        imu_refused = bool(imu_answers) and all(refused(r) for r in imu_answers)
        self._monitor.requests({n: result_name(r) for n, r in answers.items()}, imu_refused)

    def _send_due_request(self, sock: socket.socket, now: int) -> None:
        if self._fc is None or (self.transport == "udp" and self._peer is None):
            return
        command = self._requests.next_command(now, self._monitor.imu_flowing(now))
        self._publish_requests()
        if command is None:
            return
        message_id, confirmation = command
        packet = self._sender.command_long_encode(
            *self._fc, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, confirmation,
            message_id, self._requests.interval_us, 0, 0, 0, 0, 0,
        ).pack(self._sender)  # fmt: skip
        self._monitor.requested(now)
        try:
            if self.transport == "udp":
                sock.sendto(packet, self._peer)
            else:
                sock.sendall(packet)
        except OSError:
            self._monitor.count("send_failed")
            if self.transport == "tcp":
                raise  # the connection is gone: reconnect
            logger.debug("sending a request to the flight controller failed", exc_info=True)


def open_flight_controller(
    spec: str,
    odometry_sink: OdometrySink,
    imu_sink: ImuSink | None = None,
    *,
    imu_noise: ImuNoise | None = None,
) -> FlightControllerSource:
    """The ``--fc`` source: ``udp:HOST:PORT`` (listen) or ``tcp:HOST:PORT`` (connect).

    ``imu_noise``: the IMU's white noise for the ``Imu`` covariances (default: :class:`ImuNoise`).
    """
    transport, _, rest = spec.partition(":")
    host, _, port = rest.rpartition(":")
    if transport not in ("udp", "tcp") or not host or not port.isdigit():
        raise FlightControllerError(f"--fc {spec!r}: expected udp:HOST:PORT or tcp:HOST:PORT")
    try:
        return MavlinkFlightController(
            transport, host, int(port), odometry_sink, imu_sink, imu_noise=imu_noise
        )
    except OSError as exc:  # UDP: the address cannot be bound (in use, not ours)
        raise FlightControllerError(f"--fc {spec!r}: cannot listen there: {exc}") from None
