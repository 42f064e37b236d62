"""The one health policy: what each driver state and each measurement turns a light into."""

from __future__ import annotations

import math

import pytest

from agent.live import health as policy
from agent.live.monitor import SensorMonitor, ServoSpeed
from agent.live.status import AgentCounters, SystemLoad, build_status
from agent.odometry.tracker import SweepHealth
from shared import conversions as conv
from shared import msgs
from shared.timeutil import NS_PER_S
from shared.topics import TOPIC_FC_ODOMETRY, TOPIC_IMU, TOPIC_JOINT_STATES, TOPIC_SCAN

OK, WARN, ERROR, STALE = (
    msgs.DiagnosticStatus.OK,
    msgs.DiagnosticStatus.WARN,
    msgs.DiagnosticStatus.ERROR,
    msgs.DiagnosticStatus.STALE,
)
T0_NS = 1_767_225_600_000_000_000
FEED_S = 3.0
NOMINAL = policy.Arrivals(rate_hz=40.0, age_s=0.02)


def _fed_monitor(
    until_ns: int,
    *,
    laser_hz: float = 40.0,
    encoder_hz: float = 150.0,
    fc_hz: float = 100.0,
    imu_hz: float = 0.0,
    speed_rad_s: float = math.pi,
) -> SensorMonitor:
    """A monitor that saw each topic at its rate for the last few seconds up to ``until_ns``."""
    monitor = SensorMonitor()
    start_ns = until_ns - round(FEED_S * NS_PER_S)
    events: list[tuple[int, str, msgs.Message]] = []
    for topic, rate_hz in (
        (TOPIC_SCAN, laser_hz), (TOPIC_FC_ODOMETRY, fc_hz), (TOPIC_IMU, imu_hz),
    ):  # fmt: skip
        if rate_hz > 0:
            step_ns = round(NS_PER_S / rate_hz)
            message: msgs.Message = msgs.LaserScan() if topic == TOPIC_SCAN else msgs.Imu()
            events += [(t, topic, message) for t in range(start_ns, until_ns + 1, step_ns)]
    step_ns = round(NS_PER_S / encoder_hz)
    for t in range(start_ns, until_ns + 1, step_ns):
        angle_rad = speed_rad_s * (t - start_ns) / NS_PER_S % (2 * math.pi)
        events.append((t, TOPIC_JOINT_STATES, conv.joint_state_msg(t, angle_rad, speed_rad_s)))
    for t, topic, message in sorted(events, key=lambda e: e[0]):
        monitor.observe(topic, message, now_ns=t)
    return monitor


def _status(
    monitor: SensorMonitor,
    *,
    states: dict[str, str] | None = None,
    errors: dict[str, int] | None = None,
    blend: str | None = "on",
    sweep: SweepHealth | None = None,
    stamp_ns: int = T0_NS,
) -> dict[str, msgs.DiagnosticStatus]:
    array = build_status(
        stamp_ns, "d1", monitor, errors or {}, sweep or SweepHealth(900, 0.015, 0, False, 30.0),
        AgentCounters(0, 0, 0, True, 0, 0, 12), SystemLoad(20.0, 300.0),
        driver_states=states, heading_blend=blend,
    )  # fmt: skip
    return {s.name: s for s in array.status}


def _values(status: msgs.DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


DRIVERS_OK = {"laser": "streaming", "servo": "ok", "fc": "ok", "imu": "ok"}


# --- each driver state ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("state", "level", "words"),
    [
        ("streaming", OK, "40.0 Hz"),
        ("connecting", WARN, "connecting"),
        ("stalled", ERROR, "stalled"),
        ("disconnected", ERROR, "unplugged"),
        ("stopped", STALE, "stopped"),
        ("overloaded", WARN, "'overloaded'"),
    ],
)
def test_laser_driver_states(state: str, level: int, words: str) -> None:
    verdict = policy.laser_health(NOMINAL, 0.0, state)
    assert (verdict.level, words in verdict.message) == (level, True), verdict


@pytest.mark.parametrize(
    ("state", "level", "words"),
    [
        ("ok", OK, "3.14 rad/s"),
        ("connecting", WARN, "connecting"),
        ("unplugged", ERROR, "unplugged — reconnecting"),
        ("no_reply", ERROR, "not answering"),
        ("hardware_error", ERROR, "hardware error — land"),
        ("overheat", ERROR, "overheating — land"),
        ("speed_deviation", WARN, "off its setpoint"),
        ("stopped", STALE, "stopped"),
    ],
)
def test_servo_driver_states(state: str, level: int, words: str) -> None:
    speed = ServoSpeed(math.pi, 0.0)
    verdict = policy.servo_health(policy.Arrivals(150.0, 0.01), speed, 0.0, state)
    assert (verdict.level, words in verdict.message) == (level, True), verdict


@pytest.mark.parametrize(
    ("state", "level", "words"),
    [
        ("ok", OK, "100.0 Hz"),
        ("waiting", WARN, "waiting"),
        ("no_data", ERROR, "no odometry from the flight controller"),
        ("stopped", STALE, "stopped"),
    ],
)
def test_flight_controller_driver_states(state: str, level: int, words: str) -> None:
    verdict = policy.fc_health(policy.Arrivals(100.0, 0.01), state)
    assert (verdict.level, words in verdict.message) == (level, True), verdict


@pytest.mark.parametrize(
    ("state", "level", "words"),
    [
        ("ok", OK, "100.0 Hz"),
        ("waiting", WARN, "heading blend off"),
        ("no_data", WARN, "no IMU from the FC: heading blend off"),
        ("unsupported", WARN, "sends no IMU messages: heading blend off"),
        ("stopped", STALE, "stopped"),
    ],
)
def test_imu_driver_states(state: str, level: int, words: str) -> None:
    verdict = policy.imu_health(policy.Arrivals(100.0, 0.01), state, "active")
    assert (verdict.level, words in verdict.message) == (level, True), verdict


def test_a_driver_reason_wins_over_the_silence_it_causes() -> None:
    silent = policy.Arrivals(0.0, 3.0)
    assert policy.laser_health(silent, 0.0, "disconnected").message.startswith("laser unplugged")
    assert policy.laser_health(silent, 0.0, None).message == "no laser data for 3.0 s"
    fc = policy.fc_health(silent, "no_data")
    assert (fc.level, "check its link" in fc.message) == (ERROR, True)


# --- through /tam/status, with measured rates -------------------------------------------------


def test_a_servo_in_hardware_error_at_nominal_speed_is_red() -> None:
    status = _status(_fed_monitor(T0_NS), states={**DRIVERS_OK, "servo": "hardware_error"})
    servo = status["servo"]
    assert servo.level == ERROR and "land" in servo.message
    assert abs(float(_values(servo)["speed_deviation_pct"])) < 1.0  # the speed itself is fine
    assert _values(servo)["driver"] == "hardware_error"
    assert status["laser"].level == OK and _values(status["laser"])["driver"] == "streaming"


def test_without_imu_data_the_imu_is_amber_and_the_blend_off() -> None:
    status = _status(_fed_monitor(T0_NS), states={"laser": "streaming", "servo": "ok", "fc": "ok"})
    imu = status["imu"]
    assert (imu.level, imu.message) == (WARN, "no IMU from the FC: heading blend off")
    assert "driver" not in _values(imu)  # a flight controller that does not report its IMU
    assert _values(status["odometry"])["heading_blend"] == "off"
    assert status["odometry"].level == OK


def test_with_imu_data_the_blend_is_active() -> None:
    status = _status(_fed_monitor(T0_NS, imu_hz=100.0), states=DRIVERS_OK)
    assert status["imu"].level == OK and _values(status["imu"])["driver"] == "ok"
    assert _values(status["odometry"])["heading_blend"] == "active"


@pytest.mark.parametrize(
    ("pipeline", "published"),
    [("waiting", "waiting"), ("refused", "refused"), ("disabled", "disabled")],
)
def test_the_blend_state_the_pipeline_reports(pipeline: str, published: str) -> None:
    status = _status(_fed_monitor(T0_NS, imu_hz=100.0), blend=pipeline)
    assert _values(status["odometry"])["heading_blend"] == published
    if pipeline == "refused":
        assert status["imu"].level == WARN and "refused" in status["imu"].message


def test_the_simulator_is_judged_by_its_rates_alone() -> None:
    status = _status(_fed_monitor(T0_NS, imu_hz=100.0, encoder_hz=100.0), states=None)
    assert {name: s.level for name, s in status.items()} == dict.fromkeys(status, OK)
    assert all(kv.key != "driver" for s in status.values() for kv in s.values)
    later = T0_NS + NS_PER_S  # everything stopped a second ago
    stopped = _status(_fed_monitor(T0_NS, imu_hz=100.0), stamp_ns=later)
    assert [stopped[n].level for n in ("laser", "servo", "fc", "imu")] == [
        ERROR, ERROR, ERROR, WARN,
    ]  # fmt: skip
    assert stopped["laser"].message == "no laser data for 1.0 s"


def test_a_checksum_storm_turns_the_laser_red_and_clears() -> None:
    monitor = _fed_monitor(T0_NS + 4 * NS_PER_S, laser_hz=20.0)  # every other scan corrupt
    corrupt = {"laser_corrupt": 0}
    for second in range(5):
        status = _status(monitor, errors=corrupt, stamp_ns=T0_NS + second * NS_PER_S)
        corrupt = {"laser_corrupt": corrupt["laser_corrupt"] + 20}
    laser = status["laser"]
    assert laser.level == ERROR and "checksum errors on scans: 50 %" in laser.message
    assert "cable" in laser.message
    healthy = _fed_monitor(T0_NS + 5 * NS_PER_S)  # the counter stops rising: green again
    status = _status(healthy, errors=corrupt, stamp_ns=T0_NS + 5 * NS_PER_S)
    assert status["laser"].level == OK


def test_a_few_corrupt_scans_are_amber_a_single_one_no_alarm() -> None:
    lost = policy.corrupt_fraction(corrupt_per_s=3.0, good_per_s=37.0)
    verdict = policy.laser_health(policy.Arrivals(37.0, 0.02), lost, "streaming")
    assert verdict.level == WARN and "checksum errors on scans: 8 %" in verdict.message
    single = policy.corrupt_fraction(corrupt_per_s=1.0, good_per_s=39.0)
    assert policy.laser_health(policy.Arrivals(39.0, 0.02), single, "streaming").level == OK


@pytest.mark.parametrize(("lost_per_s", "level"), [(10.0, OK), (40.0, WARN), (100.0, ERROR)])
def test_servo_replies_timed_out(lost_per_s: float, level: int) -> None:
    speed = ServoSpeed(math.pi, 0.0)
    lost = policy.corrupt_fraction(corrupt_per_s=lost_per_s, good_per_s=150.0 - lost_per_s)
    arrivals = policy.Arrivals(150.0 - lost_per_s, 0.01)
    verdict = policy.servo_health(arrivals, speed, 0.0, "ok", timeouts=lost)
    assert verdict.level == level, verdict
    if level != OK:
        assert verdict.message.startswith("servo replies timed out"), verdict


@pytest.mark.parametrize(("bad_per_s", "level"), [(1.0, OK), (12.0, WARN), (40.0, ERROR)])
def test_servo_checksum_errors_are_judged_as_the_lasers(bad_per_s: float, level: int) -> None:
    """A busy host misses reply deadlines but never corrupts a reply: bad checksums are the
    cable, and count from 5 % as the laser's do."""
    speed = ServoSpeed(math.pi, 0.0)
    bad = policy.corrupt_fraction(corrupt_per_s=bad_per_s, good_per_s=150.0 - bad_per_s)
    verdict = policy.servo_health(policy.Arrivals(150.0 - bad_per_s, 0.01), speed, bad, "ok")
    assert verdict.level == level, verdict
    if level != OK:
        assert verdict.message.startswith("servo checksum errors"), verdict


@pytest.mark.parametrize(
    ("speed_rad_s", "level", "words"),
    [
        (math.pi * 0.97, OK, "-3.0 %"),
        (math.pi * 0.92, WARN, "servo speed off: 2.89 rad/s (-8.0 %)"),
        (math.pi * 0.3, ERROR, "far off"),
        (0.0, ERROR, "not turning"),
    ],
)
def test_the_measured_servo_speed(speed_rad_s: float, level: int, words: str) -> None:
    deviation_pct = 100 * (speed_rad_s - math.pi) / math.pi
    verdict = policy.servo_health(
        policy.Arrivals(150.0, 0.01), ServoSpeed(speed_rad_s, deviation_pct), 0.0, "ok"
    )
    assert (verdict.level, words in verdict.message) == (level, True), verdict


@pytest.mark.parametrize(
    ("sweep", "level", "words"),
    [
        (None, WARN, "waiting for the first sweep"),
        (SweepHealth(900, 0.02, 0, False, 30.0), OK, "tracking"),
        (SweepHealth(900, 0.02, 1, False, 30.0), WARN, "1 degenerate direction:"),
        (SweepHealth(900, 0.07, 0, False, 30.0), WARN, "poor fit: residual 7.0 cm"),
        (SweepHealth(900, 0.15, 0, False, 30.0), ERROR, "do not fit"),
    ],
)
def test_odometry_levels(sweep: SweepHealth | None, level: int, words: str) -> None:
    verdict = policy.odometry_health(sweep, policy.OdometryMeasures(0, 0.0))
    assert (verdict.level, words in verdict.message) == (level, True), verdict


def test_odometry_falling_behind() -> None:
    sweep = SweepHealth(900, 0.02, 0, False, 30.0)
    assert policy.odometry_health(sweep, policy.OdometryMeasures(3000, 0.0)).level == WARN
    assert policy.odometry_health(sweep, policy.OdometryMeasures(0, 5.0)).level == WARN


def test_system_levels() -> None:
    healthy = policy.SystemMeasures(0.0, 0, 0, recording=True)
    assert policy.system_health(healthy) == policy.Health(OK, "recording")
    failing = policy.SystemMeasures(4.0, 0, 0, recording=True)
    assert policy.system_health(failing).level == WARN
    lost = policy.SystemMeasures(0.0, 2, 1, recording=True)
    assert policy.system_health(lost) == policy.Health(
        WARN, "onboard log incomplete: 3 messages not recorded"
    )
