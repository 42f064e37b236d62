"""``tam emulate``: the laser, servo and flight-controller emulators fed by ONE simulated flight.

All three share the scenario, the seed and the wall time of simulation time 0, so the laser's
ranges, the servo's angle and the FC's pose describe the same drone: the real drivers then fly the
simulated hangar end to end (``tam agent --lidar /tmp/ttyURG --motor /tmp/ttyDXL --fc
udp:127.0.0.1:14550``).
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass

from agent.emulators.dynamixel import DEFAULT_LINK as DXL_LINK
from agent.emulators.dynamixel import DynamixelEmulator
from agent.emulators.hokuyo import DEFAULT_LINK as URG_LINK
from agent.emulators.hokuyo import HokuyoEmulator
from agent.emulators.mavlink_fc import MavlinkFcEmulator, simulator_fc_samples
from agent.sim.runner import scenario_by_name
from agent.sim.simulator import HangarSimulator

logger = logging.getLogger(__name__)

DEFAULT_FC_TARGET = ("127.0.0.1", 14550)
START_DELAY_S = 0.5
"""Simulation time 0 is this far in the future when the emulators start (they all get ready)."""
FOREVER_S = 1e9


@dataclass(frozen=True, slots=True)
class FleetSpec:
    lidar: bool = True
    motor: bool = True
    fc: bool = True
    scenario: str = "orbit"
    seed: int = 0
    lidar_link: str = URG_LINK
    motor_link: str = DXL_LINK
    motor_protocol: int = 1
    fc_target: tuple[str, int] = DEFAULT_FC_TARGET
    fc_imu_supported: bool = True
    """False: an FC that streams no IMU (answers MAV_RESULT_UNSUPPORTED when asked)."""


@contextlib.contextmanager
def running_emulators(spec: FleetSpec) -> Iterator[list[str]]:
    """Start the chosen emulators on one flight; yields a line per device for the operator."""
    scenario = scenario_by_name(spec.scenario)
    start_ns = time.time_ns() + round(START_DELAY_S * 1e9)
    lines: list[str] = []
    with contextlib.ExitStack() as stack:
        if spec.lidar:
            urg = HokuyoEmulator(spec.lidar_link, scenario.name, spec.seed, start_ns=start_ns)
            stack.enter_context(urg)
            lines.append(f"laser (Hokuyo UTM-30LX, SCIP 2.0): {spec.lidar_link}")
        if spec.motor:
            sim = HangarSimulator(scenario, spec.seed, start_ns=start_ns)
            dxl = DynamixelEmulator(
                spec.motor_link, protocol=spec.motor_protocol, servo=sim.servo, start_ns=start_ns
            )
            stack.enter_context(dxl)
            lines.append(
                f"servo (Dynamixel MX-28, protocol {spec.motor_protocol}.0): {spec.motor_link}"
            )
        if spec.fc:
            sim = HangarSimulator(scenario, spec.seed, start_ns=start_ns)
            fc = MavlinkFcEmulator(
                simulator_fc_samples(sim, FOREVER_S),
                spec.fc_target,
                imu_supported=spec.fc_imu_supported,
            )
            stack.enter_context(fc)
            host, port = spec.fc_target
            imu = (
                "HIGHRES_IMU + ATTITUDE at the rate the driver asks"
                if spec.fc_imu_supported
                else "no IMU"
            )
            lines.append(f"flight controller (MAVLink ODOMETRY, {imu}): udp:{host}:{port}")
        yield lines


def run_fleet(spec: FleetSpec) -> int:
    """Run until Ctrl-C (``tam emulate``)."""
    with running_emulators(spec) as lines:
        for line in lines:
            print(line, flush=True)  # noqa: T201 - the command's output
        with contextlib.suppress(KeyboardInterrupt):
            threading.Event().wait()
    return 0
