"""Pull a drone's onboard raw log over real Zenoh queryables (the agent's handlers), resume an
interrupted pull, and refuse a download whose checksum does not match."""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from fastapi.testclient import TestClient

from agent.live.commands import CommandCounters, answer
from agent.live.log_transfer import MAX_CHUNK_BYTES, LogTransfer
from agent.live.recorder import log_file_name
from agent.rawlog import RawLogReader, RawLogWriter
from shared import msgs
from shared.keys import command_key, topic_key
from shared.topics import TOPIC_CAMERA, TOPIC_TAM_POSE
from tests.server.conftest import wait_for
from tests.server.flights.conftest import login_operator, pose_bytes, put

IMAGES = 5
IMAGE_BYTES = 600_000
"""Random (incompressible) JPEG payloads: the log spans several 1 MiB chunks."""
AGENT_STARTED_BEFORE_S = 30


@pytest.fixture
def onboard_log(tmp_path: Path) -> Path:
    start_ns = time.time_ns() - AGENT_STARTED_BEFORE_S * 10**9
    path = tmp_path / "agent" / log_file_name("d1", start_ns)
    path.parent.mkdir()
    with RawLogWriter(path) as writer:
        for i in range(IMAGES):
            image = msgs.CompressedImage(format="jpeg", data=os.urandom(IMAGE_BYTES))
            writer.write(TOPIC_CAMERA, image, log_time_ns=start_ns + i * 10**9)
    return path


@pytest.fixture
def agent_counters(drone: zenoh.Session, onboard_log: Path) -> Iterator[CommandCounters]:
    counters = CommandCounters()
    queryables = [
        drone.declare_queryable(
            command_key("d1", command),
            lambda q, c=command, h=handler: answer(c, h, q, counters),
        )
        for command, handler in LogTransfer(onboard_log.parent).handlers().items()
    ]
    yield counters
    for queryable in queryables:
        queryable.undeclare()


def _flight(client: TestClient, drone: zenoh.Session) -> str:
    def started() -> str | None:
        put(drone, topic_key("d1", TOPIC_TAM_POSE), pose_bytes(0))
        flights = client.get("/api/flights").json()
        return flights[0]["id"] if flights else None

    flight_id: str = wait_for(started, what="a flight")
    login_operator(client)
    client.post("/api/flights/stop", json={"drone": "d1"})
    return flight_id


def _pull(client: TestClient, flight_id: str) -> dict:
    response = client.post(f"/api/flights/{flight_id}/pull-onboard")
    assert response.status_code == 202, response.text
    return wait_for(
        lambda: (
            (s := client.get(f"/api/flights/{flight_id}/onboard").json())["state"] != "pulling"
            and s
        ),
        deadline_s=20.0,
        what="the pull to end",
    )


def test_the_onboard_log_is_pulled_in_chunks_and_downloads_unchanged(
    flights_client: TestClient,
    drone: zenoh.Session,
    onboard_log: Path,
    agent_counters: CommandCounters,
) -> None:
    flight_id = _flight(flights_client, drone)
    assert flights_client.get(f"/api/flights/{flight_id}/onboard.mcap").status_code == 404
    status = _pull(flights_client, flight_id)
    assert status["state"] == "done", status
    assert status["name"] == onboard_log.name
    data = onboard_log.read_bytes()
    assert status["bytes"] == status["total"] == len(data)
    assert agent_counters.answered["logs/chunk"] == math.ceil(len(data) / MAX_CHUNK_BYTES)
    download = flights_client.get(f"/api/flights/{flight_id}/onboard.mcap")
    assert download.status_code == 200 and download.content == data
    tail = flights_client.get(
        f"/api/flights/{flight_id}/onboard.mcap", headers={"Range": "bytes=-8"}
    )
    assert tail.status_code == 206 and tail.content == data[-8:]
    folder = Path(flights_client.app.state.flights.folder)
    pulled = RawLogReader(folder / f"{flight_id}.onboard.mcap", strict=True)
    assert pulled.topics()[TOPIC_CAMERA][1] == IMAGES


def test_an_interrupted_pull_resumes_where_it_stopped(
    flights_client: TestClient,
    drone: zenoh.Session,
    onboard_log: Path,
    agent_counters: CommandCounters,
) -> None:
    flight_id = _flight(flights_client, drone)
    folder = Path(flights_client.app.state.flights.folder)
    data = onboard_log.read_bytes()
    (folder / f"{flight_id}.onboard.mcap.part").write_bytes(data[:MAX_CHUNK_BYTES])
    (folder / f"{flight_id}.onboard.json").write_text(json.dumps({"name": onboard_log.name}))
    status = _pull(flights_client, flight_id)
    assert status["state"] == "done", status
    chunks = agent_counters.answered["logs/chunk"]
    assert chunks == math.ceil(len(data) / MAX_CHUNK_BYTES) - 1  # the first one was not asked
    assert (folder / f"{flight_id}.onboard.mcap").read_bytes() == data
    assert not (folder / f"{flight_id}.onboard.mcap.part").exists()


def test_a_checksum_mismatch_discards_the_download_and_a_retry_succeeds(
    flights_client: TestClient,
    drone: zenoh.Session,
    onboard_log: Path,
    agent_counters: CommandCounters,
) -> None:
    flight_id = _flight(flights_client, drone)
    folder = Path(flights_client.app.state.flights.folder)
    (folder / f"{flight_id}.onboard.mcap.part").write_bytes(b"\0" * MAX_CHUNK_BYTES)  # wrong bytes
    (folder / f"{flight_id}.onboard.json").write_text(json.dumps({"name": onboard_log.name}))
    status = _pull(flights_client, flight_id)
    assert status["state"] == "error" and "SHA-256 mismatch" in status["error"]
    assert not (folder / f"{flight_id}.onboard.mcap.part").exists()
    assert flights_client.get(f"/api/flights/{flight_id}/onboard.mcap").status_code == 404
    assert _pull(flights_client, flight_id)["state"] == "done"
    assert (folder / f"{flight_id}.onboard.mcap").read_bytes() == onboard_log.read_bytes()


def test_pulling_needs_the_operator_and_a_known_flight(
    flights_client: TestClient, drone: zenoh.Session, agent_counters: CommandCounters
) -> None:
    flight_id = _flight(flights_client, drone)
    flights_client.post("/api/logout")
    assert flights_client.post(f"/api/flights/{flight_id}/pull-onboard").status_code == 403
    login_operator(flights_client)
    assert flights_client.post("/api/flights/%2e%2e/pull-onboard").status_code == 404
    response = flights_client.post(
        f"/api/flights/{flight_id}/pull-onboard", json={"name": "d1-missing.mcap"}
    )
    assert response.status_code == 202
    status = wait_for(
        lambda: (
            (s := flights_client.get(f"/api/flights/{flight_id}/onboard").json())["state"]
            == "error"
            and s
        ),
        what="the refusal",
    )
    assert "no onboard log" in status["error"]
