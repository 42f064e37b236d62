"""Publishing errors are counted and the flight goes on; an agent with no router still flies."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from agent.live import LiveAgent, SimSource
from agent.rawlog import RawLogReader
from shared.topics import TOPIC_SCAN, TOPIC_TAM_POSE
from tests.agent.live.zenoh_helpers import Router, free_endpoint, wait_for

DEADLINE_S = 10.0


def test_session_closed_under_the_agent_counts_errors_and_keeps_flying() -> None:
    router = Router()
    agent = LiveAgent("d2", SimSource("static", seed=1), [router.endpoint], record_dir=None)
    thread = threading.Thread(target=agent.run)
    thread.start()
    try:
        assert wait_for(lambda: agent.publisher.stats.topics[TOPIC_TAM_POSE].messages > 10,
                        DEADLINE_S)  # fmt: skip
        session = agent.publisher.session
        assert session is not None
        session.close()
        assert wait_for(lambda: agent.publisher.stats.errors > 10, DEADLINE_S)
        handled, sweeps = agent.messages, agent.pipeline.sweeps_processed
        assert wait_for(
            lambda: agent.messages > handled + 200 and agent.pipeline.sweeps_processed > sweeps,
            DEADLINE_S,
        )
        assert thread.is_alive() and agent.loop_errors == 0
        system = {s.name: s for s in agent.status().status}["system"]
        errors = {kv.key: kv.value for kv in system.values}["publish_errors"]
        assert int(errors) > 10
    finally:
        agent.stop()
        thread.join(10.0)
        router.close()
    assert not thread.is_alive()


def test_no_router_records_and_stops_promptly(tmp_path: Path) -> None:
    agent = LiveAgent("d3", SimSource("static", seed=2), [free_endpoint()], tmp_path)
    thread = threading.Thread(target=agent.run)
    thread.start()
    try:
        assert wait_for(lambda: agent.messages > 500, DEADLINE_S)
        assert not agent.publisher.connected
        assert agent.publisher.stats.topics[TOPIC_TAM_POSE].skipped > 0
    finally:
        agent.stop()
        thread.join(5.0)
    assert not thread.is_alive()
    assert agent.recorder is not None
    reader = RawLogReader(agent.recorder.path)
    assert TOPIC_SCAN in reader.topics()
    assert reader.zero_angle_rad() == pytest.approx(agent.source.zero_angle_rad)
