"""Real drivers' own states reach the operator's status panel."""

from __future__ import annotations

from agent.live.monitor import SensorMonitor
from agent.live.status import AgentCounters, SystemLoad, build_status
from shared import msgs


def _status(states: dict[str, str] | None) -> dict[str, msgs.DiagnosticStatus]:
    array = build_status(
        1_767_225_600_000_000_000, "d1", SensorMonitor(), {}, None,
        AgentCounters(0, 0, 0, True, 0, 0, 0), SystemLoad(1.0, 100.0), driver_states=states,
    )  # fmt: skip
    return {s.name: s for s in array.status}


def test_an_unplugged_laser_is_flagged_with_its_driver_state() -> None:
    status = _status({"laser": "disconnected", "servo": "ok", "fc": "ok"})
    laser = status["laser"]
    assert laser.level == msgs.DiagnosticStatus.ERROR
    assert laser.message == "laser unplugged or not answering — reconnecting"
    assert {kv.key: kv.value for kv in laser.values}["driver"] == "disconnected"
    assert "unplugged" not in status["servo"].message
    assert {kv.key: kv.value for kv in status["servo"].values}["driver"] == "ok"


def test_the_simulator_has_no_driver_values() -> None:
    status = _status(None)
    assert all(kv.key != "driver" for s in status.values() for kv in s.values)
