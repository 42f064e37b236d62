"""Reading and setting a drone's zero angle through its agent; route handlers call this.

Rules (issue #7): the value must be a finite number in (−π, π]; the drone must be online; a
drone that is flying (speed above :data:`FLYING_SPEED_M_S` over the last second of its pose
track) is only changed with ``confirm_flying``; one apply per drone at a time (a second one
concurrently → :class:`Conflict`), and ``expected_zero_angle_rad`` makes a stale apply a
:class:`Conflict` too. The agent switches atomically and replies the value in force; the change
is also recorded in the drone's active flight log when the flight library is present.

The guided calibration: :meth:`CalibrationService.start_manoeuvre` marks the start of the
calibration manoeuvre on the agent, :meth:`~CalibrationService.manoeuvre` reads how far it has
got, and an estimate with ``manoeuvre=True`` runs over exactly the data flown since the start;
:func:`methods` is what the page says about each method and what to fly.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import time
from typing import Any

import numpy as np
from fastapi import FastAPI

from agent.calibration import MANOEUVRE, PROMISES
from server.calibration import link
from server.calibration.errors import AgentUnreachable, Conflict, InvalidValue
from server.state import DroneRegistry, DroneState
from shared.timeutil import NS_PER_S

log = logging.getLogger(__name__)

FLYING_SPEED_M_S = 0.2
SPEED_WINDOW_S = 1.0
ESTIMATE_METHODS = ("auto", "wall", "motion")
DEFAULT_ESTIMATE_S = 20.0
"""An estimate over the last 20 s unless told otherwise: a wall estimate's 10–20 s hover."""
MANOEUVRE_ACTIONS = ("start",)
PREVIEW_TIMEOUT_S = 5.0
CHANGE_METADATA = "calibration_change"


def check_zero_angle(value: Any, name: str = "zero_angle_rad") -> float:
    """``value`` as a float in (−π, π], else :class:`InvalidValue`."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InvalidValue(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise InvalidValue(f"{name} must be finite, got {value!r}")
    if not -math.pi < v <= math.pi:
        raise InvalidValue(f"{name} must be in (-pi, pi] rad, got {v!r}")
    return v


def check_sigma(value: Any) -> float:
    """A zero angle's 1σ: a finite number in [0, π) rad, else :class:`InvalidValue`."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InvalidValue(f"sigma_rad must be a number, got {value!r}")
    if not (math.isfinite(value) and 0.0 <= value < math.pi):
        raise InvalidValue(f"sigma_rad must be finite and in [0, pi) rad, got {value!r}")
    return float(value)


def methods() -> dict[str, Any]:
    """What each estimation method can and cannot promise, and the manoeuvre to fly (text)."""
    return {"promises": dict(PROMISES), "manoeuvre": MANOEUVRE}


def speed_m_s(state: DroneState) -> float:
    """Horizontal+vertical speed over the last second of the drone's pose track (0 if unknown)."""
    times, positions = state.trajectory.times_ns(), state.trajectory.positions()
    if times.size < 2:
        return 0.0
    start = int(np.searchsorted(times, times[-1] - round(SPEED_WINDOW_S * NS_PER_S)))
    start = min(start, times.size - 2)
    dt_s = (times[-1] - times[start]) / NS_PER_S
    if dt_s <= 0:
        return 0.0
    return float(np.linalg.norm(positions[-1] - positions[start]) / dt_s)


class CalibrationService:
    """One per app (``app.state.calibration``)."""

    def __init__(self, app: FastAPI) -> None:
        self._app = app
        self._locks: dict[str, asyncio.Lock] = {}

    @property
    def _registry(self) -> DroneRegistry:
        registry: DroneRegistry = self._app.state.registry
        return registry

    def _online(self, drone_id: str) -> DroneState:
        state = self._registry.drone(drone_id)
        if state is None:  # routes already 404 unknown ids; kept for direct callers
            raise AgentUnreachable(f"drone {drone_id} has never been seen")
        if not state.online:
            raise AgentUnreachable(f"drone {drone_id} is offline")
        return state

    async def _query_json(
        self,
        drone_id: str,
        command: str,
        body: dict[str, Any] | None = None,
        timeout_s: float = link.QUERY_TIMEOUT_S,
    ) -> dict[str, Any]:
        self._online(drone_id)
        payload = json.dumps(body).encode("utf-8") if body is not None else None
        raw = await link.query(self._app, drone_id, command, payload, timeout_s)
        try:
            reply = json.loads(raw)
        except ValueError:
            raise AgentUnreachable(f"drone {drone_id} answered {command} with non-JSON") from None
        if not isinstance(reply, dict):
            raise AgentUnreachable(f"drone {drone_id} answered {command} with a non-object")
        return reply

    async def get(self, drone_id: str) -> dict[str, Any]:
        """The zero angle in force on the agent, its source, when it changed and the history."""
        return await self._query_json(drone_id, "calibration")

    async def apply(
        self,
        drone_id: str,
        zero_angle_rad: Any,
        *,
        confirm_flying: bool = False,
        expected_zero_angle_rad: Any = None,
        method: str = "manual",
        by: str = "operator",
        sigma_rad: Any = None,
    ) -> dict[str, Any]:
        """Set the zero angle on the agent; returns the agent's state after the change."""
        value = check_zero_angle(zero_angle_rad)
        body: dict[str, Any] = {"zero_angle_rad": value, "method": method, "by": by}
        if sigma_rad is not None:
            body["sigma_rad"] = check_sigma(sigma_rad)
        if expected_zero_angle_rad is not None:
            body["expected_zero_angle_rad"] = check_zero_angle(
                expected_zero_angle_rad, "expected_zero_angle_rad"
            )
        state = self._online(drone_id)
        speed = speed_m_s(state)
        if speed > FLYING_SPEED_M_S and not confirm_flying:
            raise Conflict(
                f"drone {drone_id} is flying ({speed:.2f} m/s): confirm to change the zero angle "
                "in flight (confirm_flying)"
            )
        lock = self._locks.setdefault(drone_id, asyncio.Lock())
        if lock.locked():
            raise Conflict(f"another operator is applying a zero angle to {drone_id} right now")
        async with lock:
            reply = await self._query_json(drone_id, "calibration", body)
        self._record(drone_id, reply, body)
        return reply

    def _record(self, drone_id: str, reply: dict[str, Any], body: dict[str, Any]) -> None:
        flights = getattr(self._app.state, "flights", None)
        if flights is None:
            return
        history = reply.get("history") or []
        last = history[-1] if history and isinstance(history[-1], dict) else {}
        record = {
            "old_zero_angle_rad": repr(last.get("old_zero_angle_rad")),
            "zero_angle_rad": repr(reply.get("zero_angle_rad")),
            "method": str(body["method"]),
            "by": str(body["by"]),
            "changed_ns": str(time.time_ns()),
        }
        try:
            flights.add_metadata(drone_id, CHANGE_METADATA, record)
        except Exception:  # the change is made; the flight log note is best effort
            log.exception("recording the calibration change of %s failed", drone_id)

    async def preview(self, drone_id: str) -> dict[str, Any]:
        """The agent's last sweep in polar form (see ``agent.live.calibration.preview_json``)."""
        reply = await self._query_json(drone_id, "calibration/preview", timeout_s=PREVIEW_TIMEOUT_S)
        reply["speed_m_s"] = speed_m_s(self._online(drone_id))
        return reply

    async def start_estimate(
        self, drone_id: str, method: Any, seconds: Any = None, *, manoeuvre: Any = False
    ) -> dict[str, Any]:
        """Start an estimate over the last ``seconds`` (default :data:`DEFAULT_ESTIMATE_S`), or
        with ``manoeuvre`` over the data since the manoeuvre's start."""
        if method not in ESTIMATE_METHODS:
            raise InvalidValue(f"method must be one of {', '.join(ESTIMATE_METHODS)}")
        if not isinstance(manoeuvre, bool):
            raise InvalidValue(f"manoeuvre must be true or false, got {manoeuvre!r}")
        if manoeuvre:
            if seconds is not None:
                raise InvalidValue("give seconds or manoeuvre, not both")
            body: dict[str, Any] = {"method": method, "manoeuvre": True}
        else:
            seconds = DEFAULT_ESTIMATE_S if seconds is None else seconds
            if isinstance(seconds, bool) or not isinstance(seconds, int | float):
                raise InvalidValue(f"seconds must be a number, got {seconds!r}")
            if not math.isfinite(float(seconds)):
                raise InvalidValue("seconds must be finite")
            body = {"method": method, "seconds": float(seconds)}
        return await self._query_json(drone_id, "calibration/estimate", body)

    async def estimate(self, drone_id: str) -> dict[str, Any]:
        return await self._query_json(drone_id, "calibration/estimate")

    async def manoeuvre(self, drone_id: str) -> dict[str, Any]:
        """How far the calibration manoeuvre has got (see ``agent.live.calibration``)."""
        return await self._query_json(drone_id, "calibration/manoeuvre")

    async def start_manoeuvre(self, drone_id: str, action: Any = "start") -> dict[str, Any]:
        """Mark the start of the calibration manoeuvre now; the progress from then."""
        if action not in MANOEUVRE_ACTIONS:
            raise InvalidValue(f"action must be one of {', '.join(MANOEUVRE_ACTIONS)}")
        return await self._query_json(drone_id, "calibration/manoeuvre", {"action": action})
