"""The agent's laser zero angle: persisted, applied live, changed and estimated over Zenoh.

Commands (``tam/<id>/cmd/...``, see :mod:`agent.live.commands`):

- ``calibration``: no payload → JSON ``{"zero_angle_rad", "source", "changed_at", "history"}``;
  payload ``{"zero_angle_rad": v, "method", "by", "sigma_rad"?, "expected_zero_angle_rad"?}`` →
  validates (finite, in (−π, π]), persists (atomic write: into the drone profile when the agent
  flies one, else a calibration file), applies to the live pipeline, records a
  ``calibration_change`` metadata record in the raw log, replies the state now in force.
- ``calibration/preview``: the last sweep's polar data (ranges, beam angles, encoder angles,
  mount), so a page can re-project it with any candidate zero angle.
- ``calibration/estimate``: payload ``{"method", "seconds"}`` starts an estimate over the last N s
  of raw data, ``{"method", "manoeuvre": true}`` over exactly the data since the manoeuvre's
  start (as far back as the ring holds); no payload → the job's state and result. The estimate
  (the motion method runs the odometry several times) works in a separate, niced process, so it
  neither holds the GIL nor competes at the flight loop's priority; it runs with the agent's own
  odometry configuration and the drone profile's FC bias figures.
- ``calibration/manoeuvre``: payload ``{"action": "start"}`` marks the start of the calibration
  manoeuvre now (a second start starts afresh); no payload → JSON progress since the start (the
  last 120 s when never started): ``predicted_sigma_rad`` (null before enough motion),
  ``target_sigma_rad``, ``along_legs``, ``across_legs``, ``legs_per_direction``, ``fraction``
  (0–1), ``done``, ``message`` (what is still to fly), ``started_ns`` (null when never
  started), ``seconds`` (since the start, in the sensors' clock; never started: the span of FC
  poses looked at) and ``instructions`` (what to fly). From the FC's poses alone (see
  :mod:`agent.live.manoeuvre`): cheap enough to poll once a second.

Refusals are :class:`CommandError` whose message starts with ``invalid:`` (bad value),
``conflict:`` (stale expected value, an estimate already running) or ``unavailable:`` (no sweep
yet), so the server can map them to HTTP 422 / 409 / 503. The value in force changes only
after the new one is persisted, in one step.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import multiprocessing
import os
import tempfile
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from agent.calibration import (
    CHOICES,
    CalibrationError,
    FcBiasPrior,
    estimate_zero_angle,
    wrap_angle,
)
from agent.calibration.buffer import DEFAULT_KEEP_S
from agent.live.commands import CommandError
from agent.live.manoeuvre import CalibrationRing, Manoeuvre
from agent.live.pipeline import SweepSnapshot
from agent.odometry.config import TamConfig
from agent.offline.log_data import RawLogData
from shared.errors import TamError
from shared.timeutil import NS_PER_S

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

DEFAULT_CALIBRATION_DIR = Path("~/.config/tam")
HISTORY_LIMIT = 50
MAX_TEXT = 80
PREVIEW_BEAM_STRIDE = 3
"""Every 3rd beam (0.75°) of the last sweep goes to the preview: ~14 k points."""
MIN_ESTIMATE_S = 5.0
"""Shortest span (s) an estimate is started over: fewer than five sweeps tell neither method
anything."""
ESTIMATE_NICENESS = 10
INVALID = "invalid: "
CONFLICT = "conflict: "
UNAVAILABLE = "unavailable: "
STALE_TOLERANCE_RAD = 1e-9


def default_calibration_file(drone_id: str) -> Path:
    """``~/.config/tam/<drone_id>.calibration.json``."""
    return (DEFAULT_CALIBRATION_DIR / f"{drone_id}.calibration.json").expanduser()


@dataclass(frozen=True, slots=True)
class Change:
    """One change of the zero angle: old → new (rad), how, by whom, when (epoch s)."""

    old_zero_angle_rad: float
    zero_angle_rad: float
    method: str
    by: str
    changed_at: float


@dataclass(slots=True)
class CalibrationState:
    zero_angle_rad: float
    source: str
    changed_at: float | None = None
    history: list[Change] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {
            "zero_angle_rad": self.zero_angle_rad,
            "source": self.source,
            "changed_at": self.changed_at,
            "history": [asdict(c) for c in self.history],
        }


def load_state(path: Path) -> CalibrationState | None:
    """The persisted state, or None when the file is missing or unreadable (logged)."""
    try:
        raw = json.loads(path.read_text())
        zero = raw["zero_angle_rad"]
        if isinstance(zero, bool) or not isinstance(zero, int | float) or not _in_range(zero):
            raise ValueError(f"zero_angle_rad {zero!r} out of range")
        history = [Change(**c) for c in raw.get("history", [])][-HISTORY_LIMIT:]
        return CalibrationState(float(zero), str(raw.get("source", "file")),
                                raw.get("changed_at"), history)  # fmt: skip
    except FileNotFoundError:
        return None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        logger.error("ignoring calibration file %s: %s", path, exc)
        return None


def save_state(path: Path, state: CalibrationState) -> None:
    """Write ``state`` atomically (temporary file in the same folder, fsync, rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name, suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(state.to_json(), f, indent=1)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class StateStore(Protocol):
    """Where the zero angle in force is persisted."""

    def load(self) -> CalibrationState | None: ...

    def save(self, state: CalibrationState, sigma_rad: float | None) -> None:
        """Persist ``state`` atomically; raises ``OSError`` or a ``TamError`` on failure."""


@dataclass(frozen=True, slots=True)
class CalibrationFile:
    """A JSON calibration file (:func:`load_state` / :func:`save_state`): the simulated drone's,
    which flies without a profile file."""

    path: Path

    def load(self) -> CalibrationState | None:
        return load_state(self.path)

    def save(self, state: CalibrationState, sigma_rad: float | None) -> None:
        del sigma_rad
        save_state(self.path, state)


def _in_range(v: float) -> bool:
    return math.isfinite(v) and -math.pi < v <= math.pi


class _Pipeline(Protocol):
    latest_sweep: SweepSnapshot | None

    def set_zero_angle(self, zero_angle_rad: float) -> None: ...


class _Recorder(Protocol):
    def add_metadata(self, name: str, data: dict[str, str]) -> bool: ...


class _Publisher(Protocol):
    def add_command(self, command: str, handler: Callable[[bytes | None], bytes]) -> None: ...


def _parse_object(payload: bytes) -> dict[str, Any]:
    try:
        body = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CommandError(f"{INVALID}payload is not JSON ({exc})") from None
    if not isinstance(body, dict):
        raise CommandError(f"{INVALID}payload must be a JSON object")
    return body


def _number(body: dict[str, Any], key: str) -> float:
    v = body.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise CommandError(f"{INVALID}{key} must be a number, got {v!r}")
    if not _in_range(float(v)):
        raise CommandError(f"{INVALID}{key} must be finite and in (-pi, pi], got {v!r}")
    return float(v)


def _sigma(body: dict[str, Any]) -> float | None:
    v = body.get("sigma_rad")
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int | float) or not (0.0 <= v < math.pi):
        raise CommandError(f"{INVALID}sigma_rad must be a number in [0, pi), got {v!r}")
    return float(v)


def _text(body: dict[str, Any], key: str, default: str) -> str:
    v = body.get(key, default)
    if not isinstance(v, str) or not 0 < len(v) <= MAX_TEXT:
        raise CommandError(f"{INVALID}{key} must be a string of 1..{MAX_TEXT} characters")
    return v


class AgentCalibration:
    """The zero angle in force on this agent, and its four command handlers."""

    def __init__(
        self,
        drone_id: str,
        zero_angle_rad: float,
        source: str,
        calibration_file: Path | None = None,
        keep_s: float = DEFAULT_KEEP_S,
        *,
        store: StateStore | None = None,
        config: TamConfig | None = None,
        fc_prior: FcBiasPrior | None = None,
        T_base_mount: FloatArray | None = None,
    ) -> None:
        """``store`` persists changes (e.g. :class:`agent.live.profile_store.ProfileStore`);
        without one, ``calibration_file`` (a :class:`CalibrationFile`) does, if given. A value
        already stored wins over ``zero_angle_rad``. Estimates and the manoeuvre's progress use
        the odometry configuration ``config`` the agent flies with, the drone profile's FC bias
        figures ``fc_prior`` and its laser mount ``T_base_mount`` (defaults: the estimators'
        own, and the mount received on ``/tf_static``)."""
        self.drone_id = drone_id
        if store is None and calibration_file is not None:
            store = CalibrationFile(calibration_file)
        self._store = store
        stored = store.load() if store is not None else None
        self.state = stored or CalibrationState(wrap_angle(zero_angle_rad), source)
        if stored is not None:
            logger.info("zero angle %.6f rad from %s", stored.zero_angle_rad, store)
        self.ring = CalibrationRing(keep_s)
        self.config = config
        self.fc_prior = fc_prior
        self.manoeuvre = Manoeuvre(self.ring, fc_prior, T_base_mount)
        self._pipeline: _Pipeline | None = None
        self._recorder: _Recorder | None = None
        self._lock = threading.Lock()
        self._job: dict[str, Any] = {"state": "idle"}
        self._job_thread: threading.Thread | None = None

    @property
    def zero_angle_rad(self) -> float:
        return self.state.zero_angle_rad

    @property
    def source(self) -> str:
        return self.state.source

    def attach(self, pipeline: _Pipeline, recorder: _Recorder | None) -> None:
        """The pipeline that gets new values, and the raw log that records changes."""
        self._pipeline, self._recorder = pipeline, recorder

    def register(self, publisher: _Publisher) -> None:
        publisher.add_command("calibration", self.handle_calibration)
        publisher.add_command("calibration/preview", self.handle_preview)
        publisher.add_command("calibration/estimate", self.handle_estimate)
        publisher.add_command("calibration/manoeuvre", self.handle_manoeuvre)

    # -- cmd/calibration ---------------------------------------------------------------------

    def handle_calibration(self, payload: bytes | None) -> bytes:
        if payload:
            self.apply(_parse_object(payload))
        with self._lock:
            return json.dumps(self.state.to_json()).encode("utf-8")

    def apply(self, body: dict[str, Any]) -> CalibrationState:
        """Validate, persist, apply and record a change (see the module docstring)."""
        new = _number(body, "zero_angle_rad")
        method = _text(body, "method", "manual")
        by = _text(body, "by", "unknown")
        sigma = _sigma(body)
        expected = (
            _number(body, "expected_zero_angle_rad") if "expected_zero_angle_rad" in body else None
        )
        with self._lock:
            old = self.state.zero_angle_rad
            if expected is not None and abs(expected - old) > STALE_TOLERANCE_RAD:
                raise CommandError(
                    f"{CONFLICT}the zero angle in force is {old!r} rad, not the expected "
                    f"{expected!r} (changed by someone else?)"
                )
            change = Change(old, new, method, by, time.time())
            history = [*self.state.history, change][-HISTORY_LIMIT:]
            state = CalibrationState(new, method, change.changed_at, history)
            if self._store is not None:
                try:
                    self._store.save(state, sigma)
                except (OSError, TamError) as exc:
                    raise CommandError(f"cannot persist the calibration: {exc}") from None
            self.state = state
            if self._pipeline is not None:
                self._pipeline.set_zero_angle(new)
            if self._recorder is not None:
                self._recorder.add_metadata(
                    "calibration_change",
                    {
                        "old_zero_angle_rad": repr(old),
                        "zero_angle_rad": repr(new),
                        "method": method,
                        "by": by,
                        "changed_ns": str(round(change.changed_at * NS_PER_S)),
                    },
                )
        logger.info("zero angle %.6f → %.6f rad (%s, by %s)", old, new, method, by)
        return state

    # -- cmd/calibration/preview -------------------------------------------------------------

    def handle_preview(self, payload: bytes | None) -> bytes:
        del payload
        sweep = self._pipeline.latest_sweep if self._pipeline is not None else None
        if sweep is None:
            raise CommandError(f"{UNAVAILABLE}no sweep yet: is the laser spinning?")
        return json.dumps(preview_json(sweep, self.zero_angle_rad)).encode("utf-8")

    # -- cmd/calibration/estimate ------------------------------------------------------------

    def handle_estimate(self, payload: bytes | None) -> bytes:
        if payload:
            body = _parse_object(payload)
            unknown = sorted(set(body) - {"method", "seconds", "manoeuvre"})
            if unknown:
                raise CommandError(f"{INVALID}unknown field(s) {', '.join(unknown)}")
            method = body.get("method", "auto")
            if method not in CHOICES:
                raise CommandError(f"{INVALID}method must be one of {', '.join(CHOICES)}")
            over_manoeuvre = body.get("manoeuvre", False)
            if not isinstance(over_manoeuvre, bool):
                raise CommandError(f"{INVALID}manoeuvre must be true or false")
            if over_manoeuvre:
                if "seconds" in body:
                    raise CommandError(f"{INVALID}give seconds or manoeuvre, not both")
                start_ns, seconds = self._manoeuvre_span()
            else:
                start_ns, seconds = None, self._seconds(body.get("seconds", 20.0))
            self._start_job(str(method), seconds, start_ns)
        with self._lock:
            return json.dumps(self._job).encode("utf-8")

    def _seconds(self, seconds: Any) -> float:
        keep_s = self.ring.keep_ns / NS_PER_S
        if (
            isinstance(seconds, bool)
            or not isinstance(seconds, int | float)
            or not (MIN_ESTIMATE_S <= seconds <= keep_s)
        ):
            raise CommandError(
                f"{INVALID}seconds must be a number in [{MIN_ESTIMATE_S:g}, {keep_s:g}]"
            )
        return float(seconds)

    def _manoeuvre_span(self) -> tuple[int, float]:
        """The manoeuvre's start (bounded by what the ring holds) and its span so far (s)."""
        started = self.manoeuvre.started_ns
        if started is None:
            raise CommandError(f"{CONFLICT}no manoeuvre started: start it, fly it, then estimate")
        seconds = min(self.manoeuvre.span_s(), self.ring.keep_ns / NS_PER_S)
        if seconds < MIN_ESTIMATE_S:
            raise CommandError(
                f"{UNAVAILABLE}only {seconds:.1f} s flown since the manoeuvre's start "
                f"(an estimate needs {MIN_ESTIMATE_S:g} s; the manoeuvre takes about 70 s)"
            )
        return started, seconds

    def _start_job(self, method: str, seconds: float, start_ns: int | None) -> None:
        with self._lock:
            if self._job_thread is not None and self._job_thread.is_alive():
                raise CommandError(f"{CONFLICT}an estimate is already running")
            self._job = {"state": "running", "method": method, "seconds": seconds,
                         "manoeuvre_started_ns": start_ns, "started_at": time.time(),
                         "result": None, "error": None}  # fmt: skip
            self._job_thread = threading.Thread(
                target=self._run_job, args=(method, seconds, start_ns), name="tam-calibrate",
                daemon=True,
            )  # fmt: skip
            self._job_thread.start()

    def _run_job(self, method: str, seconds: float, start_ns: int | None) -> None:
        result: dict[str, Any] | None = None
        error: str | None = None
        try:
            zero = self.zero_angle_rad
            if start_ns is None:
                data = self.ring.data(seconds, zero)
            else:
                data = self.ring.data_since(start_ns, zero)
            spawn = multiprocessing.get_context("spawn")  # no fork of a threaded process
            with ProcessPoolExecutor(max_workers=1, mp_context=spawn) as pool:
                job = pool.submit(estimate_in_child, data, method, self.config, self.fc_prior)
                result = job.result()
        except CalibrationError as exc:
            error = str(exc)
        except Exception as exc:  # the flight goes on
            logger.exception("zero-angle estimate failed")
            error = f"internal error: {type(exc).__name__}"
        with self._lock:
            self._job = {**self._job, "state": "failed" if error else "done",
                         "result": result, "error": error, "finished_at": time.time()}  # fmt: skip

    # -- cmd/calibration/manoeuvre ------------------------------------------------------------

    def handle_manoeuvre(self, payload: bytes | None) -> bytes:
        if payload:
            body = _parse_object(payload)
            unknown = sorted(set(body) - {"action"})
            if unknown:
                raise CommandError(f"{INVALID}unknown field(s) {', '.join(unknown)}")
            action = body.get("action")
            if action != "start":
                raise CommandError(f'{INVALID}action must be "start", got {action!r}')
            started = self.manoeuvre.start()
            logger.info("calibration manoeuvre started at %d ns", started)
        try:
            progress = self.manoeuvre.progress()
        except CalibrationError as exc:
            raise CommandError(f"{UNAVAILABLE}{exc}") from None
        return json.dumps(progress).encode("utf-8")


def estimate_in_child(
    data: RawLogData,
    method: str,
    config: TamConfig | None = None,
    fc_prior: FcBiasPrior | None = None,
) -> dict[str, Any]:
    """The estimate as JSON, run in the estimator process at a lower priority, with the agent's
    odometry configuration and the profile's FC bias figures."""
    with contextlib.suppress(OSError):  # not allowed: run at the normal priority
        os.nice(ESTIMATE_NICENESS)
    return estimate_zero_angle(data, method, config=config, fc_prior=fc_prior).to_json()


def preview_json(sweep: SweepSnapshot, zero_angle_in_force_rad: float) -> dict[str, Any]:
    """Polar data of a sweep, every :data:`PREVIEW_BEAM_STRIDE`-th beam: per point the range
    (m, 0 = no return) and the encoder angle (θ − zero angle, wrapped to [0, 2π)); per beam α."""
    from agent.lidar.geometry import beam_angles_rad

    stride = PREVIEW_BEAM_STRIDE
    ranges = sweep.ranges_m[:, ::stride]
    encoder = np.mod(sweep.theta_rad[:, ::stride] - sweep.zero_angle_rad, 2.0 * np.pi)
    alpha = beam_angles_rad(sweep.ranges_m.shape[1])[::stride]
    r = np.round(np.where(np.isfinite(ranges), ranges, 0.0), 3)
    return {
        "t0_ns": sweep.t0_ns,
        "zero_angle_rad": zero_angle_in_force_rad,
        "sweep_zero_angle_rad": sweep.zero_angle_rad,
        "scans": int(ranges.shape[0]),
        "beams": int(ranges.shape[1]),
        "alpha_rad": np.round(alpha, 7).tolist(),
        "ranges_m": r.reshape(-1).tolist(),
        "encoder_rad": np.round(encoder, 7).reshape(-1).tolist(),
        "T_base_mount": np.asarray(sweep.T_base_mount).tolist(),
    }
