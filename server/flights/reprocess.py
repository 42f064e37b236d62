"""Reprocess a flight with hindsight: ``tam process``'s pipeline over the drone's onboard raw log.

Flying, the agent matches each sweep once and its poses are final (the forward pass); the flight
log holds those. After landing the whole flight can be solved again at once: the onboard raw log
(pulled first if it is not here yet: :mod:`server.flights.pull`) goes through the same
registration, odometry, mapping and hindsight pose graph as ``tam process`` (default
configuration, the log's own zero angle), in a child process so the server stays responsive.
The trajectory is written atomically as ``<id>.processed.tum``; from then on it is the flight's
trajectory where it covers it (:meth:`FlightLibrary.trajectory`), and ``after`` (the image
service's retag) recomputes the photos' tags against it, each change recorded.

At most one job per flight; ``state`` goes ``pulling`` → ``processing`` → ``done`` | ``error``,
with ``progress`` (0–1) of the current stage.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from multiprocessing.connection import Connection
from multiprocessing.sharedctypes import Synchronized
from pathlib import Path
from typing import Any

from server.flights.catalog import Catalog
from server.flights.errors import FlightBusy, PullError
from server.flights.ids import ONBOARD_SUFFIX, PROCESSED_PART_SUFFIX, PROCESSED_SUFFIX
from server.flights.pull import OnboardPuller, PullStatus
from server.flights.stats import FlightInfo

log = logging.getLogger(__name__)

POLL_S = 0.2
"""How often the job thread looks at its child process."""

AfterReprocess = Callable[[str], int]
"""Called with the flight id once its processed trajectory is in place; returns how many image
tags it changed."""


class ReprocessError(Exception):
    """The raw log could not be processed (unreadable, no scans, the child died)."""


@dataclass(slots=True)
class ReprocessStatus:
    state: str
    progress: float = 0.0
    """0–1 of the current stage (``pulling``: bytes; ``processing``: scans registered)."""
    error: str | None = None
    warning: str | None = None
    """The onboard log was damaged: what was readable was processed."""
    poses: int = 0
    sweeps: int = 0
    knots_smoothed: int = 0
    retagged: int = 0
    seconds: float = 0.0


def process_to_tum(raw: str, out: str, progress: Synchronized[float], conn: Connection) -> None:
    """Child process: ``tam process`` ``raw`` into the TUM file ``out``; sends a summary dict
    (or ``{"error": ...}``) on ``conn``."""
    try:
        from agent.odometry.config import TamConfig
        from agent.offline.log_data import load_raw_log, write_tum
        from agent.offline.process import process_log

        def on_progress(done: int, total: int) -> None:
            progress.value = done / max(total, 1)

        data = load_raw_log(Path(raw))
        if not data.scans:
            raise ReprocessError(f"{Path(raw).name} holds no laser scans")
        result = process_log(data, TamConfig(), on_progress=on_progress)
        if not len(result.trajectory):
            raise ReprocessError(f"{Path(raw).name}: the odometry produced no poses")
        write_tum(Path(out), result.trajectory)
        conn.send(
            {
                "poses": len(result.trajectory),
                "sweeps": len(result.sweeps),
                "knots_smoothed": result.knots_smoothed,
                "warning": data.damage or None,
            }
        )
    except Exception as exc:  # reported to the job, which fails with it
        conn.send({"error": f"{type(exc).__name__}: {exc}"})
    finally:
        conn.close()


class Reprocessor:
    """Runs at most one reprocessing per flight, each on its own thread (the pipeline itself
    in a child process)."""

    def __init__(self, catalog: Catalog, puller: OnboardPuller) -> None:
        self._catalog = catalog
        self._puller = puller
        self._lock = threading.Lock()
        self._status: dict[str, ReprocessStatus] = {}
        self._pulls: dict[str, PullStatus] = {}

    def status(self, flight_id: str) -> dict[str, Any]:
        """The job's status; ``done`` for a flight reprocessed before (this server run or an
        earlier one), ``none`` if it never was."""
        with self._lock:
            status = self._status.get(flight_id)
            pull = self._pulls.get(flight_id)
        if status is not None:
            out = asdict(status)
            if status.state == "pulling" and pull is not None and pull.total:
                out["progress"] = pull.bytes / pull.total
            return out
        if self._catalog.side_path(flight_id, PROCESSED_SUFFIX).is_file():
            return asdict(ReprocessStatus("done", progress=1.0))
        return asdict(ReprocessStatus("none"))

    def is_running(self, flight_id: str) -> bool:
        with self._lock:
            status = self._status.get(flight_id)
        return status is not None and status.state in ("pulling", "processing")

    def start(self, flight: FlightInfo, after: AfterReprocess | None = None) -> dict[str, Any]:
        """Start in the background; :class:`FlightBusy` if this flight's job is running."""
        with self._lock:
            current = self._status.get(flight.id)
            if current is not None and current.state in ("pulling", "processing"):
                raise FlightBusy(f"flight {flight.id} is already being reprocessed")
            self._status[flight.id] = status = ReprocessStatus("processing")
        threading.Thread(
            target=self._run, args=(flight, status, after), name="reprocess", daemon=True
        ).start()
        return asdict(status)

    def _run(
        self, flight: FlightInfo, status: ReprocessStatus, after: AfterReprocess | None
    ) -> None:
        started = time.monotonic()
        try:
            raw = self._onboard_log(flight, status)
            status.state, status.progress = "processing", 0.0
            summary = self._process(flight.id, raw, status)
            status.poses, status.sweeps = int(summary["poses"]), int(summary["sweeps"])
            status.knots_smoothed = int(summary["knots_smoothed"])
            status.warning = summary.get("warning")
            status.retagged = after(flight.id) if after is not None else 0
        except (ReprocessError, PullError, OSError) as exc:
            status.state, status.error = "error", str(exc)
            log.warning("reprocessing %s failed: %s", flight.id, exc)
            return
        except Exception as exc:  # the retag failing must not leave the job "running"
            status.state, status.error = "error", f"{type(exc).__name__}: {exc}"
            log.exception("reprocessing %s failed", flight.id)
            return
        status.seconds = time.monotonic() - started
        status.state, status.progress = "done", 1.0
        log.info("flight %s reprocessed in %.1f s: %d poses, %d tags changed", flight.id,
                 status.seconds, status.poses, status.retagged)  # fmt: skip

    def _onboard_log(self, flight: FlightInfo, status: ReprocessStatus) -> Path:
        """The flight's onboard raw log, pulled from the drone first if it is not here."""
        path = self._catalog.side_path(flight.id, ONBOARD_SUFFIX)
        if path.is_file() and not path.is_symlink():
            return path
        if self._puller.is_pulling(flight.id):
            raise PullError("the onboard log is being pulled; reprocess once it is here")
        pull = PullStatus("pulling")
        with self._lock:
            self._pulls[flight.id] = pull
        status.state = "pulling"
        try:
            return self._puller.pull(flight, None, pull)
        except PullError as exc:
            raise PullError(f"the onboard log is needed and could not be pulled: {exc}") from None
        finally:
            with self._lock:
                self._pulls.pop(flight.id, None)

    def _process(self, flight_id: str, raw: Path, status: ReprocessStatus) -> dict[str, Any]:
        part = self._catalog.side_path(flight_id, PROCESSED_PART_SUFFIX)
        ctx = multiprocessing.get_context("spawn")  # never fork a server with live threads
        progress = ctx.Value("d", 0.0)
        receive, send = ctx.Pipe(duplex=False)
        child = ctx.Process(
            target=process_to_tum,
            args=(str(raw), str(part), progress, send),
            name=f"reprocess-{flight_id}",
            daemon=True,
        )
        child.start()
        send.close()
        summary: dict[str, Any] | None = None
        try:
            while summary is None:
                if receive.poll(POLL_S):
                    try:
                        summary = receive.recv()
                    except EOFError:
                        break
                status.progress = float(progress.value)
                if summary is None and not child.is_alive() and not receive.poll(0):
                    break
            child.join(timeout=10.0)
        finally:
            receive.close()
            if child.is_alive():
                child.kill()
        if summary is None:
            part.unlink(missing_ok=True)
            raise ReprocessError(f"the processing child died (exit code {child.exitcode})")
        if "error" in summary:
            part.unlink(missing_ok=True)
            raise ReprocessError(f"{raw.name}: {summary['error']}")
        os.replace(part, self._catalog.side_path(flight_id, PROCESSED_SUFFIX))
        return summary
