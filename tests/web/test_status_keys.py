"""The operator page reads exactly the status keys the agent publishes (one contract, two sides)."""

from __future__ import annotations

import re

from agent.live.monitor import SensorMonitor
from agent.live.status import AgentCounters, SystemLoad, build_status
from agent.odometry.tracker import SweepHealth
from shared import msgs
from web import STATIC_DIR


def _page_keys() -> set[str]:
    js = (STATIC_DIR / "app.js").read_text()
    block = re.search(r"const STATUS_KEYS = Object\.freeze\(\{(.*?)\}\);", js, re.S)
    assert block is not None
    return set(re.findall(r':\s*"([a-z_]+\.[a-z_]+)"', block.group(1)))


def _status(counters: AgentCounters) -> msgs.DiagnosticArray:
    """The agent's status after a sweep, with these counters."""
    return build_status(
        1_767_225_600_000_000_000,
        "d1",
        SensorMonitor(),
        {},
        SweepHealth(120, 0.01, 0, False, 40.0),
        counters,
        SystemLoad(12.0, 300.0),
    )


def test_every_key_the_page_reads_is_published_by_the_agent() -> None:
    status = _status(AgentCounters(0, 0, 0, True, 0, 0, 3))
    published = {f"{s.name}.{kv.key}" for s in status.status for kv in s.values}
    wanted = _page_keys()
    assert len(wanted) >= 8
    assert wanted <= published, sorted(wanted - published)


def test_the_odometry_status_carries_the_live_re_solves() -> None:
    status = _status(AgentCounters(0, 0, 0, True, 0, 0, 30, resolves=14, resolve_ms=9.5))
    (odometry,) = [s for s in status.status if s.name == "odometry"]
    values = {kv.key: kv.value for kv in odometry.values}
    assert (values["resolves"], float(values["resolve_ms"])) == ("14", 9.5)
