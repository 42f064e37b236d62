"""Pull a drone's onboard raw log beside its flight, over the agent's Zenoh commands
(``cmd/logs``, ``cmd/logs/chunk``: :mod:`agent.live.log_transfer`).

The log is fetched in 1 MiB chunks into ``<id>.onboard.mcap.part`` (its source name kept in
``<id>.onboard.json``), so an interrupted pull resumes from the part's size; once complete its
SHA-256 is checked against the agent's and it becomes ``<id>.onboard.mcap``. A mismatch throws
the part away (the next pull starts over). Without a name, the onboard log of the flight is the
drone's latest one that started before the flight ended.
"""

from __future__ import annotations

import calendar
import hashlib
import json
import logging
import os
import re
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from server.flights.catalog import Catalog
from server.flights.errors import FlightBusy, PullError
from server.flights.ids import ONBOARD_PART_META_SUFFIX, ONBOARD_PART_SUFFIX, ONBOARD_SUFFIX
from server.flights.stats import FlightInfo
from shared.keys import command_key

log = logging.getLogger(__name__)

CHUNK_BYTES = 1 << 20
QUERY_TIMEOUT_S = 5.0
CHUNK_ATTEMPTS = 3
HASH_BLOCK_BYTES = 1 << 20
_LOG_STAMP_RE = re.compile(r"^(?P<drone>.+)-(?P<stamp>\d{8}T\d{6})\.(?P<ms>\d{3})Z\.mcap$")

SessionGetter = Callable[[], Any]


@dataclass(slots=True)
class PullStatus:
    """Where a pull is: ``state`` is ``pulling``, ``done`` or ``error``."""

    state: str
    name: str | None = None
    bytes: int = 0
    total: int = 0
    error: str | None = None


def log_start_s(name: str, drone_id: str) -> float | None:
    """Start time (epoch s) in an onboard log name ``<drone>-YYYYmmddTHHMMSS.mmmZ.mcap``."""
    match = _LOG_STAMP_RE.match(name)
    if match is None or match["drone"] != drone_id:
        return None
    seconds = calendar.timegm(time.strptime(match["stamp"], "%Y%m%dT%H%M%S"))
    return seconds + int(match["ms"]) / 1000


def choose_log(logs: list[dict[str, Any]], flight: FlightInfo) -> dict[str, Any]:
    """The drone's latest onboard log that started before the flight ended."""
    end_s = (flight.start or time.time()) + flight.duration
    dated = [(log_start_s(str(e.get("name")), flight.drone), e) for e in logs]
    before = [(s, e) for s, e in dated if s is not None and s <= end_s]
    if not before:
        raise PullError(f"drone {flight.drone} has no onboard log from before this flight")
    return max(before, key=lambda pair: pair[0])[1]


class OnboardPuller:
    """Runs at most one pull per flight, each on its own thread."""

    def __init__(self, catalog: Catalog, session: SessionGetter) -> None:
        self._catalog = catalog
        self._session = session
        self._lock = threading.Lock()
        self._status: dict[str, PullStatus] = {}

    def status(self, flight_id: str) -> dict[str, Any]:
        """The pull's status; ``done`` for a flight whose onboard log is already here."""
        with self._lock:
            status = self._status.get(flight_id)
        if status is not None:
            return asdict(status)
        done = self._catalog.side_path(flight_id, ONBOARD_SUFFIX)
        if done.is_file():
            size = done.stat().st_size
            return asdict(PullStatus("done", bytes=size, total=size))
        return asdict(PullStatus("none"))

    def is_pulling(self, flight_id: str) -> bool:
        with self._lock:
            status = self._status.get(flight_id)
        return status is not None and status.state == "pulling"

    def start(self, flight: FlightInfo, name: str | None = None) -> dict[str, Any]:
        """Start pulling in the background; :class:`FlightBusy` if a pull is running."""
        with self._lock:
            current = self._status.get(flight.id)
            if current is not None and current.state == "pulling":
                raise FlightBusy(f"the onboard log of {flight.id} is already being pulled")
            self._status[flight.id] = status = PullStatus("pulling", name=name)
        threading.Thread(
            target=self._run, args=(flight, name, status), name="onboard-pull", daemon=True
        ).start()
        return asdict(status)

    def pull(self, flight: FlightInfo, name: str | None, status: PullStatus) -> Path:
        """The whole pull, blocking; returns the onboard log's path."""
        session = self._session()
        if session is None:
            raise PullError("the server has no Zenoh session")
        logs = json.loads(self._query(session, command_key(flight.drone, "logs"), None))["logs"]
        if name is None:
            entry = choose_log(logs, flight)
        else:
            found: dict[str, Any] | None = next((e for e in logs if e.get("name") == name), None)
            if found is None:
                raise PullError(f"drone {flight.drone} has no onboard log {name!r}")
            entry = found
        name, total, expected = str(entry["name"]), int(entry["size"]), str(entry["sha256"])
        status.name, status.total = name, total
        part = self._catalog.side_path(flight.id, ONBOARD_PART_SUFFIX)
        meta = self._catalog.side_path(flight.id, ONBOARD_PART_META_SUFFIX)
        if _part_source(meta) != name or (part.exists() and part.stat().st_size > total):
            part.unlink(missing_ok=True)
        meta.write_text(json.dumps({"name": name}))
        digest = _hash_file(part)
        chunk_key = command_key(flight.drone, "logs/chunk")
        with part.open("ab") as out:
            offset = out.tell()
            status.bytes = offset
            while offset < total:
                request = {
                    "name": name,
                    "offset": offset,
                    "length": min(CHUNK_BYTES, total - offset),
                }
                data = self._chunk(session, chunk_key, request)
                if not data:
                    raise PullError(f"{name} ended at {offset} of {total} bytes")
                out.write(data)
                digest.update(data)
                offset += len(data)
                status.bytes = offset
            out.flush()
            os.fsync(out.fileno())
        if digest.hexdigest() != expected:
            part.unlink(missing_ok=True)
            meta.unlink(missing_ok=True)
            raise PullError(f"{name}: SHA-256 mismatch, the partial download was discarded")
        done = self._catalog.side_path(flight.id, ONBOARD_SUFFIX)
        os.replace(part, done)
        meta.unlink(missing_ok=True)
        return done

    def _run(self, flight: FlightInfo, name: str | None, status: PullStatus) -> None:
        started = time.monotonic()
        try:
            path = self.pull(flight, name, status)
        except (PullError, OSError, ValueError, KeyError, TypeError) as exc:
            status.state, status.error = "error", str(exc)
            log.warning("pulling the onboard log of %s failed: %s", flight.id, exc)
            return
        status.state = "done"
        elapsed = time.monotonic() - started
        log.info("onboard log of %s pulled: %s, %d bytes in %.1f s", flight.id, path.name,
                 status.bytes, elapsed)  # fmt: skip

    def _chunk(self, session: Any, key: str, request: dict[str, Any]) -> bytes:
        payload = json.dumps(request).encode()
        for attempt in range(1, CHUNK_ATTEMPTS + 1):
            try:
                return self._query(session, key, payload)
            except PullError as exc:
                if attempt == CHUNK_ATTEMPTS or "refused" in str(exc):
                    raise
                log.info("chunk at %d: %s; retrying", request["offset"], exc)
        raise AssertionError("unreachable")

    @staticmethod
    def _query(session: Any, key: str, payload: bytes | None) -> bytes:
        for reply in session.get(key, payload=payload, timeout=QUERY_TIMEOUT_S):
            if reply.ok is not None:
                return bytes(reply.ok.payload.to_bytes())
            message = reply.err.payload.to_bytes().decode("utf-8", "replace")
            raise PullError(f"the drone refused {key}: {message}")
        raise PullError(f"no answer to {key} within {QUERY_TIMEOUT_S:.0f} s")


def _part_source(meta: Path) -> str | None:
    try:
        name = json.loads(meta.read_text()).get("name")
    except (OSError, ValueError, AttributeError):
        return None
    return name if isinstance(name, str) else None


def _hash_file(path: Path) -> Any:
    digest = hashlib.sha256()
    if path.exists():
        with path.open("rb") as stream:
            while block := stream.read(HASH_BLOCK_BYTES):
                digest.update(block)
    return digest
