"""``/tam/status``: one ``DiagnosticArray`` a second with what the operator's panel shows.

Statuses (``name``) and their keys (``KeyValue.key``, values as decimal strings):

- ``laser``: ``rate_hz``, ``age_s`` (since the last message), ``dropped``, ``corrupt``
- ``servo``: ``rate_hz``, ``age_s``, ``speed_rad_s``, ``speed_deviation_pct`` (from π rad/s),
  ``corrupt``
- ``fc``: ``rate_hz``, ``age_s``
- ``imu``: ``rate_hz``, ``age_s`` (optional sensor: always OK)
- ``odometry``: ``sweeps``, ``correspondences``, ``residual_rms_m``, ``degenerate_directions``,
  ``still``, ``processing_ms``, ``queue_depth``, ``dropped``, ``resolves`` (live re-solves of the
  pose graph so far) and ``resolve_ms`` (the last one's CPU time)
- ``system``: ``cpu_percent``, ``rss_mb``, ``publish_errors``, ``record_errors``,
  ``record_dropped``, ``recording``

``level`` is OK/WARN/ERROR per DESIGN §7 (e.g. servo off by more than 5 % → WARN).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from agent.live.monitor import SensorMonitor
from agent.odometry.tracker import SweepHealth
from shared import conversions as conv
from shared import msgs
from shared.topics import TOPIC_FC_ODOMETRY, TOPIC_IMU, TOPIC_JOINT_STATES, TOPIC_SCAN

NOMINAL_LASER_HZ = 40.0
NOMINAL_ENCODER_HZ = 100.0
NOMINAL_FC_HZ = 100.0
RATE_WARN_FRACTION = 0.9
"""A sensor below 90 % of its nominal rate is WARN."""
STALE_AFTER_S = 0.5
"""A sensor silent this long is ERROR (with the 1 Hz status: shown within 1.5 s, DESIGN §7)."""
SERVO_DEVIATION_WARN_PCT = 5.0

NORMAL_DRIVER_STATES = frozenset({"streaming", "ok"})
"""Driver states in which a sensor is healthy (Hokuyo ``streaming``; servo and FC ``ok``)."""

OK, WARN, ERROR = (
    msgs.DiagnosticStatus.OK,
    msgs.DiagnosticStatus.WARN,
    msgs.DiagnosticStatus.ERROR,
)


@dataclass(frozen=True, slots=True)
class SystemLoad:
    cpu_percent: float
    rss_mb: float


@dataclass(frozen=True, slots=True)
class AgentCounters:
    publish_errors: int
    record_errors: int
    record_dropped: int
    recording: bool
    odometry_dropped: int
    odometry_queue_depth: int
    sweeps: int
    resolves: int = 0
    resolve_ms: float = float("nan")


def _status(
    level: int, name: str, message: str, hw: str, **values: object
) -> msgs.DiagnosticStatus:
    return msgs.DiagnosticStatus(
        level=level,
        name=name,
        message=message,
        hardware_id=hw,
        values=[msgs.KeyValue(key=k, value=_text(v)) for k, v in values.items()],
    )


def _text(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _rate_level(rate_hz: float, nominal_hz: float, age_s: float) -> tuple[int, str]:
    if age_s > STALE_AFTER_S:
        return ERROR, "no data" if age_s == float("inf") else f"no data for {age_s:.1f} s"
    if rate_hz < RATE_WARN_FRACTION * nominal_hz:
        return WARN, f"slow: {rate_hz:.1f} Hz"
    return OK, f"{rate_hz:.1f} Hz"


def _rate_age(monitor: SensorMonitor, topic: str, now_ns: int) -> tuple[float, float]:
    return monitor.rate_hz(topic, now_ns), monitor.age_s(topic, now_ns)


def build_status(
    stamp_ns: int,
    drone_id: str,
    monitor: SensorMonitor,
    source_errors: Mapping[str, int],
    health: SweepHealth | None,
    counters: AgentCounters,
    load: SystemLoad,
    driver_states: Mapping[str, str] | None = None,
) -> msgs.DiagnosticArray:
    """``driver_states`` (real sensors): each driver's own state, added as a ``driver`` value and
    to the message when the driver is not in its normal state."""
    states = driver_states or {}
    laser_hz, laser_age = _rate_age(monitor, TOPIC_SCAN, stamp_ns)
    level, text = _rate_level(laser_hz, NOMINAL_LASER_HZ, laser_age)
    laser = _status(
        level, "laser", text, drone_id, rate_hz=laser_hz, age_s=laser_age,
        dropped=source_errors.get("laser_dropped", 0),
        corrupt=source_errors.get("laser_corrupt", 0),
    )  # fmt: skip
    servo_hz, servo_age = _rate_age(monitor, TOPIC_JOINT_STATES, stamp_ns)
    level, text = _rate_level(servo_hz, NOMINAL_ENCODER_HZ, servo_age)
    speed = monitor.servo_speed()
    speed_rad_s = speed.speed_rad_s if speed else 0.0
    deviation = speed.deviation_pct if speed else -100.0
    if level == OK and abs(deviation) > SERVO_DEVIATION_WARN_PCT:
        level, text = WARN, f"speed off by {deviation:+.1f} %"
    servo = _status(
        level, "servo", text, drone_id, rate_hz=servo_hz, age_s=servo_age,
        speed_rad_s=speed_rad_s, speed_deviation_pct=deviation,
        corrupt=source_errors.get("servo_corrupt", 0),
    )  # fmt: skip
    fc_hz, fc_age = _rate_age(monitor, TOPIC_FC_ODOMETRY, stamp_ns)
    level, text = _rate_level(fc_hz, NOMINAL_FC_HZ, fc_age)
    fc = _status(level, "fc", text, drone_id, rate_hz=fc_hz, age_s=fc_age)
    imu_hz, imu_age = _rate_age(monitor, TOPIC_IMU, stamp_ns)
    imu = _status(OK, "imu", f"{imu_hz:.1f} Hz", drone_id, rate_hz=imu_hz, age_s=imu_age)
    odometry = _odometry_status(drone_id, health, counters)
    system = _status(
        WARN if counters.publish_errors or counters.record_errors else OK, "system",
        "recording" if counters.recording else "not recording", drone_id,
        cpu_percent=load.cpu_percent, rss_mb=load.rss_mb,
        publish_errors=counters.publish_errors, record_errors=counters.record_errors,
        record_dropped=counters.record_dropped, recording=counters.recording,
    )  # fmt: skip
    for entry in (laser, servo, fc):
        state = states.get(entry.name)
        if state is not None:
            entry.values.append(msgs.KeyValue(key="driver", value=state))
            if state not in NORMAL_DRIVER_STATES:
                entry.message = f"{entry.message} (driver {state})"
                entry.level = max(entry.level, WARN)
    return msgs.DiagnosticArray(
        header=conv.header(stamp_ns, ""), status=[laser, servo, fc, imu, odometry, system]
    )


def _odometry_status(
    drone_id: str, health: SweepHealth | None, counters: AgentCounters
) -> msgs.DiagnosticStatus:
    if health is None:
        return _status(
            WARN, "odometry", "waiting for the first sweep", drone_id, sweeps=counters.sweeps,
            queue_depth=counters.odometry_queue_depth, dropped=counters.odometry_dropped,
        )  # fmt: skip
    level, text = OK, "tracking"
    if health.degenerate_directions:
        level, text = WARN, f"{health.degenerate_directions} degenerate directions"
    if counters.odometry_dropped:
        level, text = WARN, f"{counters.odometry_dropped} samples dropped"
    return _status(
        level, "odometry", text, drone_id, sweeps=counters.sweeps,
        correspondences=health.correspondences, residual_rms_m=health.residual_rms_m,
        degenerate_directions=health.degenerate_directions, still=health.still,
        processing_ms=health.processing_ms, queue_depth=counters.odometry_queue_depth,
        dropped=counters.odometry_dropped, resolves=counters.resolves,
        resolve_ms=counters.resolve_ms,
    )  # fmt: skip
