"""Replay over HTTP and the websocket: open a flight, seek, play, step; sessions are isolated
from each other and from the live view; unknown or non-plain ids are 404."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from starlette.testclient import WebSocketTestSession

from server.app import create_app
from server.replay import replay_extension
from shared.timeutil import NS_PER_S
from tests.server.conftest import make_settings, wait_for
from tests.server.replay.flightlog import LATENCY_NS, T_odom_base_at, WrittenFlight, write_flight

DURATION_S = 10.0
POSITION_TOL_M = 1e-6


@pytest.fixture
def flights(tmp_path: Path) -> dict[str, WrittenFlight]:
    folder = tmp_path / "data" / "flights"
    folder.mkdir(parents=True)
    return {
        "f1": write_flight(folder / "f1.mcap", DURATION_S, drone_id="d1"),
        "f2": write_flight(folder / "f2.mcap", DURATION_S, drone_id="d2"),
    }


@pytest.fixture
def client(
    tmp_path: Path, endpoint: str, flights: dict[str, WrittenFlight]
) -> Iterator[TestClient]:
    app = create_app(make_settings(tmp_path, endpoint, dev=True), extensions=[replay_extension])
    with TestClient(app) as test_client:
        yield test_client


def _open(client: TestClient, flight: str) -> dict[str, Any]:
    response = client.post("/api/replay", json={"flight": flight})
    assert response.status_code == 201, response.text
    body: dict[str, Any] = response.json()
    return body


def _until(ws: WebSocketTestSession, kind: str, check: Any = lambda ev: True) -> dict[str, Any]:
    for _ in range(500):
        event: dict[str, Any] = ws.receive_json()
        if event.get("type") == kind and check(event):
            return event
    raise AssertionError(f"no {kind} event")


def _expected_position(flight: WrittenFlight, t_ns: int) -> np.ndarray:
    log_ns = max(n for n in flight.pose_log_ns if n <= t_ns)
    return T_odom_base_at(log_ns - LATENCY_NS)[:3, 3]


def test_open_seek_shows_the_logged_pose_in_events_and_scene(
    client: TestClient, flights: dict[str, WrittenFlight]
) -> None:
    flight = flights["f1"]
    session = _open(client, "f1")
    assert session["drone"] == "d1" and session["flight"] == "f1"
    assert session["start"] == pytest.approx(flight.pose_log_ns[0] / NS_PER_S)
    assert session["viser_url"] == f"/viser-replay/{session['session']}/"
    with client.websocket_connect(session["ws_url"]) as ws:
        snapshot = _until(ws, "snapshot")
        assert [d["id"] for d in snapshot["drones"]] == ["d1"]
        ws.send_json({"cmd": "seek", "offset_s": 6.3})
        t_ns = flight.pose_log_ns[0] + 6_300_000_000
        expected = _expected_position(flight, t_ns)
        pose = _until(
            ws,
            "pose",
            lambda ev: np.allclose(ev["pose"]["position"], expected, atol=POSITION_TOL_M),
        )
        assert pose["drone"] == "d1"
        clock = _until(ws, "replay")
        assert clock["t"] == pytest.approx(t_ns / NS_PER_S) and not clock["playing"]
    replay = client.app.state.replay.get(session["session"])  # type: ignore[attr-defined]
    body = replay.scene._drones["d1"].body
    np.testing.assert_allclose(body.position, expected, atol=POSITION_TOL_M)
    assert len(replay.scene._drones["d1"].map) > 0
    # The 3D view of this session is served under its own prefix.
    page = client.get(session["viser_url"])
    assert page.status_code == 200 and "<html" in page.text.lower()


def test_play_advances_step_and_bad_commands(
    client: TestClient, flights: dict[str, WrittenFlight]
) -> None:
    session = _open(client, "f1")
    replay = client.app.state.replay.get(session["session"])  # type: ignore[attr-defined]
    with client.websocket_connect(session["ws_url"]) as ws:
        ws.send_json({"cmd": "speed", "value": 10})
        ws.send_json({"cmd": "play"})
        start = session["start"]
        _until(ws, "pose", lambda ev: ev["last_seen"] > start + 2.0)
        ws.send_json({"cmd": "pause"})
        paused = _until(ws, "replay", lambda ev: not ev["playing"])
        assert paused["speed"] == 10.0 and paused["t"] > start + 2.0
        ws.send_json({"cmd": "step", "direction": 1, "what": "sweep"})
        stepped = _until(ws, "replay", lambda ev: ev["t"] != paused["t"])
        sweeps = np.asarray(flights["f1"].sweep_log_ns) / NS_PER_S
        assert stepped["t"] == pytest.approx(sweeps[sweeps > paused["t"]][0])
        ws.send_json({"cmd": "speed", "value": 50})
        error = _until(ws, "error")
        assert "speed" in error["detail"]
        ws.send_text("not json")
        assert "JSON" in _until(ws, "error")["detail"]
    assert replay.lag_percentiles_ms()["p95"] < 1e4


def test_playing_stops_at_the_end_and_says_so(client: TestClient) -> None:
    session = _open(client, "f1")
    with client.websocket_connect(session["ws_url"]) as ws:
        ws.send_json({"cmd": "seek", "offset_s": DURATION_S - 1.0})
        ws.send_json({"cmd": "speed", "value": 10})
        ws.send_json({"cmd": "play"})
        _until(ws, "replay", lambda ev: ev["playing"])
        end = _until(ws, "replay", lambda ev: not ev["playing"])
        assert end["t"] == pytest.approx(session["end"])


def test_sessions_do_not_disturb_each_other_or_the_live_view(
    client: TestClient, flights: dict[str, WrittenFlight]
) -> None:
    a, b = _open(client, "f1"), _open(client, "f1")
    c = _open(client, "f2")
    manager = client.app.state.replay  # type: ignore[attr-defined]
    ports = {manager.get(s["session"]).scene.port for s in (a, b, c)}
    assert len(ports) == 3
    with client.websocket_connect(a["ws_url"]) as ws:
        ws.send_json({"cmd": "seek", "offset_s": 8.0})
        _until(ws, "replay", lambda ev: ev["t"] > a["start"] + 7.9)
    body_b = manager.get(b["session"]).scene._drones["d1"].body
    first = T_odom_base_at(flights["f1"].pose_log_ns[0] - LATENCY_NS)[:3, 3]
    np.testing.assert_allclose(body_b.position, first, atol=POSITION_TOL_M)  # b stayed at start
    assert manager.get(c["session"]).scene.drone_ids == ["d2"]
    assert client.app.state.registry.snapshot() == []  # type: ignore[attr-defined]
    assert client.get("/api/drones").json() == []
    # Closing one replay of a flight leaves the other replay of it working.
    assert client.delete(f"/api/replay/{a['session']}").status_code == 204
    with client.websocket_connect(b["ws_url"]) as ws:
        ws.send_json({"cmd": "seek", "offset_s": 5.0})
        _until(ws, "replay", lambda ev: ev["t"] > b["start"] + 4.9)


def test_close_and_unknown_ids_are_404(client: TestClient) -> None:
    for flight in ("nope", "../flights/f1", "f1.mcap", "a/b", ""):
        response = client.post("/api/replay", json={"flight": flight})
        assert response.status_code == 404, flight
        assert "detail" in response.json()
    session = _open(client, "f1")
    sid = session["session"]
    assert client.get(f"/api/replay/{sid}").json()["flight"] == "f1"
    assert client.delete(f"/api/replay/{sid}").status_code == 204
    for path in (f"/api/replay/{sid}", f"/viser-replay/{sid}/", "/viser-replay/..%2F/x"):
        assert client.get(path).status_code == 404, path
    assert client.delete(f"/api/replay/{sid}").status_code == 404


def test_idle_session_is_reaped(client: TestClient) -> None:
    session = _open(client, "f1")
    manager = client.app.state.replay  # type: ignore[attr-defined]
    assert client.portal.call(manager.reap, time.monotonic()) == []  # type: ignore[union-attr]
    later = time.monotonic() + 10_000.0
    assert client.portal.call(manager.reap, later) == [session["session"]]  # type: ignore[union-attr]
    wait_for(lambda: client.get(f"/api/replay/{session['session']}").status_code == 404)
