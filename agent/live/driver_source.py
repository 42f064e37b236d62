"""The real sensors as the live agent's :class:`~agent.live.sources.SensorSource`: the Hokuyo,
Dynamixel and flight-controller drivers, each on its own thread, merged into one stream of
``(topic, message)`` for the pipeline and the onboard recorder. Everything about the drone (ports,
servo bus, FC endpoint, the laser mount, the zero angle) comes from its profile; nothing here
knows the simulator."""

from __future__ import annotations

import contextlib
import logging
import math
import queue
import time
from collections.abc import Iterator, Mapping

from agent.drivers.dynamixel import DynamixelDriver
from agent.drivers.flight_controller import open_flight_controller
from agent.drivers.hokuyo.driver import HokuyoDriver
from agent.drivers.mavlink_imu import ImuNoise
from agent.profile import DroneProfile, T_base_laser_mount
from shared import conversions as conv
from shared import msgs
from shared.topics import (
    TOPIC_FC_ODOMETRY,
    TOPIC_IMU,
    TOPIC_JOINT_STATES,
    TOPIC_SCAN,
    TOPIC_TF_STATIC,
)

logger = logging.getLogger(__name__)

QUEUE_SIZE = 4000
"""Messages buffered between the driver threads and the agent (~10 s at full rate)."""
_POLL_S = 0.2
_CLOSED = object()


class DriverSource:
    """The drivers of ``profile``'s devices: every driver message, in arrival order."""

    def __init__(
        self,
        profile: DroneProfile,
        *,
        lidar: str | None = None,
        motor: str | None = None,
        fc: str | None = None,
    ) -> None:
        """``lidar``, ``motor`` and ``fc`` replace the profile's ports (the command line's)."""
        devices = profile.devices
        self.profile = profile
        self.T_base_mount = T_base_laser_mount(profile)
        self._queue: queue.Queue[object] = queue.Queue(QUEUE_SIZE)
        self.dropped = 0
        self.laser = HokuyoDriver(lidar or devices.laser.port, lambda m: self._put(TOPIC_SCAN, m))
        servo = devices.servo
        self.servo = DynamixelDriver(
            motor or servo.port,
            lambda m: self._put(TOPIC_JOINT_STATES, m),
            protocol=servo.protocol,
            dxl_id=servo.id,
            baudrate=servo.baud,
        )
        gyro_density = math.radians(profile.sensors.gyro.noise_density_deg_s_sqrt_hz)
        self.fc = open_flight_controller(
            fc or devices.fc.endpoint,
            lambda m: self._put(TOPIC_FC_ODOMETRY, m),
            imu_sink=lambda m: self._put(TOPIC_IMU, m),
            imu_noise=ImuNoise(gyro_noise_density_rad_s_sqrt_hz=gyro_density),
        )
        self._closed = False

    def _put(self, topic: str, msg: msgs.Message) -> None:
        try:
            self._queue.put_nowait((topic, msg))
        except queue.Full:
            self.dropped += 1

    def __iter__(self) -> Iterator[tuple[str, msgs.Message]]:
        yield TOPIC_TF_STATIC, conv.tf_static_msg(time.time_ns(), self.T_base_mount)
        self.laser.start()
        self.servo.start()
        self.fc.start()
        try:
            while not self._closed:
                try:
                    item = self._queue.get(timeout=_POLL_S)
                except queue.Empty:
                    continue
                if item is _CLOSED:
                    return
                yield item  # type: ignore[misc]
        finally:
            self._stop_drivers()

    def _stop_drivers(self) -> None:
        for stop in (self.laser.stop, self.servo.close, self.fc.close):
            try:
                stop()
            except Exception:  # a driver failing to stop must not keep the others running
                logger.exception("stopping a driver failed")

    def close(self) -> None:
        self._closed = True
        with contextlib.suppress(queue.Full):
            self._queue.put_nowait(_CLOSED)

    def error_counts(self) -> Mapping[str, int]:
        laser = self.laser.stats()
        servo = self.servo.health()
        return {
            "laser_dropped": laser.dropped,
            "laser_corrupt": laser.corrupt,
            "servo_corrupt": servo.errors.get("corrupt", 0),
            "servo_timeouts": servo.errors.get("timeout", 0),
            "source_dropped": self.dropped,
        }

    def driver_states(self) -> Mapping[str, str]:
        fc = self.fc.health()
        return {
            "laser": self.laser.state,
            "servo": self.servo.health().state,
            "fc": fc.state,
            "imu": fc.imu_state,
        }
