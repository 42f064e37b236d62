"""Reprocess a landed flight from its onboard raw log: pulled over real Zenoh queryables (the
agent's handlers), solved again with ``tam process``'s pipeline in a child process, the flight's
trajectory replaced by it and its photos retagged; bad input fails cleanly and loses nothing."""

from __future__ import annotations

import io
import shutil
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from fastapi.testclient import TestClient

from agent.live.commands import CommandCounters, answer
from agent.live.log_transfer import LogTransfer
from agent.live.recorder import log_file_name
from agent.offline.log_data import RawLogData, load_raw_log
from agent.offline.process import process_log
from agent.offline.setup import log_setup
from agent.sim.runner import write_sim_log
from server.flights import reprocess
from server.flights.library import REPROCESS_MARGIN_NS
from server.images.store import RETAG_REPROCESSED
from shared import camera, msgs, tagging
from shared.conversions import odometry_msg
from shared.keys import command_key
from shared.topics import TOPIC_TAM_POSE
from shared.tum import parse_tum
from tests.server.conftest import wait_for
from tests.server.images.conftest import jpeg_bytes, login_operator, put

LOG_S = 8.0
EXPOSURE_AFTER_S = 5.0
RO_DECIMATION = 10
"""The flight's live /tam/pose: RO at 10 Hz (so that reprocessing visibly moves the tags)."""
DONE_WITHIN_S = 90.0


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("reprocess") / "orbit.mcap"
    write_sim_log("orbit", LOG_S, 4, path, progress=False)
    return path


@pytest.fixture(scope="module")
def sim_data(sim_log: Path) -> RawLogData:
    return load_raw_log(sim_log)


@pytest.fixture
def agent_logs(tmp_path: Path, sim_log: Path, drone: zenoh.Session) -> Iterator[Path]:
    """The drone's onboard log folder (the sim log, named as the agent names its runs), served
    by the agent's own log-transfer handlers."""
    folder = tmp_path / "agent"
    folder.mkdir()
    shutil.copy(sim_log, folder / log_file_name("d1", time.time_ns() - 30 * 10**9))
    counters = CommandCounters()
    queryables = [
        drone.declare_queryable(
            command_key("d1", command),
            lambda q, c=command, h=handler: answer(c, h, q, counters),
        )
        for command, handler in LogTransfer(folder).handlers().items()
    ]
    yield folder
    for queryable in queryables:
        queryable.undeclare()


def _fly_ro(
    client: TestClient, drone: zenoh.Session, data: RawLogData, first_s: float = LOG_S
) -> str:
    """A flight whose live /tam/pose is the log's RO (its first ``first_s``); landed; its id."""
    early = data.ro.stamps_ns <= data.ro.stamps_ns[0] + round(first_s * 1e9)
    stamps = data.ro.stamps_ns[early][::RO_DECIMATION]
    T = data.ro.T[early][::RO_DECIMATION]
    for stamp, pose in zip(stamps, T, strict=True):
        put(drone, TOPIC_TAM_POSE, msgs.encode(odometry_msg(int(stamp), pose)))
    images = client.app.state.images  # type: ignore[attr-defined]
    wait_for(lambda: images.poses.latest_ns("d1") == int(stamps[-1]), what="every pose")
    flight_id = str(client.get("/api/flights").json()[0]["id"])
    login_operator(client)
    assert client.post("/api/flights/stop", json={"drone": "d1"}).status_code == 200
    wait_for(lambda: client.get(f"/api/flights/{flight_id}").json()["state"] == "complete")
    return flight_id


def _upload(client: TestClient, flight_id: str, exposure_ns: int) -> dict[str, Any]:
    files = {"file": ("IMG_0001.JPG", jpeg_bytes(exposure_ns), "image/jpeg")}
    response = client.post(f"/api/flights/{flight_id}/images", files=files)
    assert response.status_code == 201, response.text
    image: dict[str, Any] = response.json()["image"]
    return image


def _finished(client: TestClient, flight_id: str) -> dict[str, Any]:
    def ended() -> dict[str, Any] | None:
        status: dict[str, Any] = client.get(f"/api/flights/{flight_id}/reprocess").json()
        return None if status["state"] in ("pulling", "processing") else status

    result: dict[str, Any] = wait_for(ended, deadline_s=DONE_WITHIN_S, what="the reprocessing")
    return result


def _zip_readme(client: TestClient, flight_id: str) -> str:
    response = client.get(f"/api/flights/{flight_id}/inspection.zip")
    assert response.status_code == 200
    with zipfile.ZipFile(io.BytesIO(response.content)) as archive:
        return archive.read("README.txt").decode()


def _trajectory(client: TestClient, flight_id: str) -> tuple[np.ndarray, np.ndarray]:
    response = client.get(f"/api/flights/{flight_id}/trajectory.tum")
    assert response.status_code == 200
    return parse_tum(response.text)


def test_reprocessing_pulls_solves_replaces_the_trajectory_and_retags(
    client: TestClient, drone: zenoh.Session, agent_logs: Path, sim_data: RawLogData
) -> None:
    flight_id = _fly_ro(client, drone, sim_data)
    exposure_ns = int(sim_data.ro.stamps_ns[0]) + round(EXPOSURE_AFTER_S * 1e9) + 3_000_000
    before = _upload(client, flight_id, exposure_ns)
    assert client.get(f"/api/flights/{flight_id}/reprocess").json()["state"] == "none"
    assert "Poses: as the drone streamed them" in _zip_readme(client, flight_id)
    assert client.get("/api/flights").json()[0]["refine"] == "none"

    started = client.post(f"/api/flights/{flight_id}/reprocess")
    assert started.status_code == 202, started.text
    again = client.post(f"/api/flights/{flight_id}/reprocess")  # the child takes seconds
    assert again.status_code == 409 and "already" in again.json()["detail"]
    status = _finished(client, flight_id)
    assert status["state"] == "done", status
    assert status["progress"] == 1.0 and status["retagged"] == 1 and status["error"] is None
    assert status["poses"] == len(sim_data.ro) and status["sweeps"] >= 5
    assert status["releveled_deg"] is None  # 8 s: too few sweeps to re-level on the floor
    assert client.get(f"/api/flights/{flight_id}/onboard").json()["state"] == "done"
    listed = {f["id"]: f for f in client.get("/api/flights").json()}
    assert listed[flight_id]["refine"] == "done"  # the page needs no request per row
    assert client.get(f"/api/flights/{flight_id}").json()["refine"] == "done"

    setup = log_setup(sim_data)  # what `tam process` gives: the log's profile
    offline = process_log(setup.data, setup.config).trajectory
    stamps, T = _trajectory(client, flight_id)
    inside = np.isin(offline.stamps_ns, stamps)
    assert inside.sum() > 0.8 * len(offline)  # the flight's span, at RO's 100 Hz now
    np.testing.assert_allclose(T[np.isin(stamps, offline.stamps_ns)], offline.T[inside],
                               atol=1e-6)  # fmt: skip

    image = client.get(f"/api/flights/{flight_id}/images").json()["images"][0]
    expected = tagging.tag_image(
        offline.stamps_ns, offline.T, exposure_ns, camera.camera_mount()
    ).to_dict()
    np.testing.assert_allclose(image["tag"]["position"], expected["position"], atol=1e-6)
    moved = np.linalg.norm(np.subtract(image["tag"]["position"], before["tag"]["position"]))
    assert moved > 0.01  # RO was centimetres off after 5 s
    assert image["retags"][-1]["cause"] == RETAG_REPROCESSED
    assert "Poses: refined after the flight" in _zip_readme(client, flight_id)


def test_a_recording_flight_is_not_reprocessed(
    client: TestClient, drone: zenoh.Session, sim_data: RawLogData
) -> None:
    put(drone, TOPIC_TAM_POSE, msgs.encode(odometry_msg(int(sim_data.ro.stamps_ns[0]),
                                                        sim_data.ro.T[0])))  # fmt: skip
    flight_id = str(wait_for(lambda: client.get("/api/flights").json(), what="a flight")[0]["id"])
    login_operator(client)
    response = client.post(f"/api/flights/{flight_id}/reprocess")
    assert response.status_code == 409 and "recording" in response.json()["detail"]
    assert client.post("/api/flights/no-such-flight/reprocess").status_code == 404


def test_reprocessing_needs_the_operator(
    client: TestClient, drone: zenoh.Session, sim_data: RawLogData
) -> None:
    flight_id = _fly_ro(client, drone, sim_data)
    client.post("/api/logout")
    response = client.post(f"/api/flights/{flight_id}/reprocess")
    assert response.status_code == 403 and "operator" in response.json()["detail"]
    assert client.get(f"/api/flights/{flight_id}/reprocess").json()["state"] == "none"


def test_a_corrupt_onboard_log_fails_cleanly_and_loses_nothing(
    client: TestClient, drone: zenoh.Session, sim_data: RawLogData
) -> None:
    flight_id = _fly_ro(client, drone, sim_data)
    exposure_ns = int(sim_data.ro.stamps_ns[0]) + round(EXPOSURE_AFTER_S * 1e9)
    image = _upload(client, flight_id, exposure_ns)
    stamps_before, T_before = _trajectory(client, flight_id)
    folder = Path(client.app.state.flights.folder)  # type: ignore[attr-defined]
    (folder / f"{flight_id}.onboard.mcap").write_bytes(b"\x89MCAP0\r\n" + b"not a log" * 100)

    assert client.post(f"/api/flights/{flight_id}/reprocess").status_code == 202
    status = _finished(client, flight_id)
    assert status["state"] == "error" and f"{flight_id}.onboard.mcap" in status["error"]
    assert not (folder / f"{flight_id}.processed.tum").exists()
    assert not (folder / f"{flight_id}.processed.tum.part").exists()
    stamps_after, T_after = _trajectory(client, flight_id)
    np.testing.assert_array_equal(stamps_after, stamps_before)
    np.testing.assert_array_equal(T_after, T_before)
    listed = client.get(f"/api/flights/{flight_id}/images").json()["images"]
    assert [i["tag"] for i in listed] == [image["tag"]]


def test_without_the_drone_the_pull_fails_with_a_reason(
    client: TestClient, drone: zenoh.Session, sim_data: RawLogData
) -> None:
    flight_id = _fly_ro(client, drone, sim_data)  # no log-transfer handlers: nobody answers
    assert client.post(f"/api/flights/{flight_id}/reprocess").status_code == 202
    status = _finished(client, flight_id)
    assert status["state"] == "error"
    assert "onboard log is needed and could not be pulled" in status["error"]


def test_a_server_shutdown_stops_the_child_and_leaves_no_part(
    client: TestClient,
    drone: zenoh.Session,
    sim_data: RawLogData,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(reprocess, "CHILD_MODULE", "tests.server.images.slow_reprocess_child")
    flight_id = _fly_ro(client, drone, sim_data)
    folder = Path(client.app.state.flights.folder)  # type: ignore[attr-defined]
    (folder / f"{flight_id}.onboard.mcap").write_bytes(b"the child never reads it")
    assert client.post(f"/api/flights/{flight_id}/reprocess").status_code == 202
    url = f"/api/flights/{flight_id}/reprocess"
    wait_for(lambda: client.get(url).json()["progress"] == 0.25, deadline_s=20.0,
             what="the child's progress")  # fmt: skip
    assert (folder / f"{flight_id}.processed.tum.part").exists()
    started = time.monotonic()
    client.app.state.flights.reprocessing.close()  # type: ignore[attr-defined]
    status = _finished(client, flight_id)
    assert time.monotonic() - started < 5.0
    assert status["state"] == "error" and "shut down" in status["error"]
    assert not (folder / f"{flight_id}.processed.tum.part").exists()
    assert not (folder / f"{flight_id}.processed.tum").exists()


def test_only_the_log_up_to_the_flights_end_is_processed(
    client: TestClient, drone: zenoh.Session, agent_logs: Path, sim_data: RawLogData
) -> None:
    """An agent's onboard log runs on after the flight (the next one, the demo's loop): the
    reprocessing stops REPROCESS_MARGIN past the flight's last pose."""
    flight_id = _fly_ro(client, drone, sim_data, first_s=2.0)
    assert client.post(f"/api/flights/{flight_id}/reprocess").status_code == 202
    status = _finished(client, flight_id)
    assert status["state"] == "done", status
    folder = Path(client.app.state.flights.folder)  # type: ignore[attr-defined]
    stamps, _ = parse_tum((folder / f"{flight_id}.processed.tum").read_text())
    flight_end = int(sim_data.ro.stamps_ns[0]) + 2 * 10**9
    assert stamps[-1] <= flight_end + REPROCESS_MARGIN_NS
    assert status["poses"] == len(stamps) < len(sim_data.ro)


def test_a_truncated_onboard_log_is_refined_as_far_as_it_reads(
    client: TestClient, drone: zenoh.Session, sim_log: Path, sim_data: RawLogData
) -> None:
    """A log cut mid-chunk (the drone's battery, a pull of a log still being written): what is
    readable is processed and the status says what was lost."""
    flight_id = _fly_ro(client, drone, sim_data)
    folder = Path(client.app.state.flights.folder)  # type: ignore[attr-defined]
    data = sim_log.read_bytes()
    (folder / f"{flight_id}.onboard.mcap").write_bytes(data[: int(len(data) * 0.8)])
    assert client.post(f"/api/flights/{flight_id}/reprocess").status_code == 202
    status = _finished(client, flight_id)
    assert status["state"] == "done", status
    assert status["warning"] and 0 < status["poses"] < len(sim_data.ro)
