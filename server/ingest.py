"""Zenoh side of the server: a router session whose samples reach :class:`DroneRegistry` on the
asyncio loop.

Zenoh callbacks run on Zenoh threads and only copy the payload, hand it to the raw listeners
(flight recorder) and schedule a drain with ``loop.call_soon_threadsafe``. Every (drone, topic)
has one pending slot, latest wins: a slow loop makes the server skip stale poses and sweeps, never
grow a queue. Decoding happens on the loop; a payload that does not decode, or an unknown topic,
is counted on its drone and logged (rate-limited); nothing else is affected.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
import time
from dataclasses import dataclass
from typing import Any

import zenoh

from server.errors import StartupError
from server.state import DroneRegistry
from shared import msgs
from shared.keys import KEY_ROOT, ZenohKeyError, all_topics_selector, parse_topic_key
from shared.topics import TOPIC_TYPES
from shared.zenoh_config import router_config

log = logging.getLogger(__name__)

LIVELINESS_SELECTOR = f"{KEY_ROOT}/*/alive"
MAX_PENDING_KEYS = 4096
"""Distinct (drone, topic) slots waiting for the loop; samples beyond are dropped and logged."""
WARNING_INTERVAL_S = 5.0
"""At most one warning per (drone, topic, reason) in this interval."""


@dataclass(slots=True)
class _Pending:
    raw: bytes
    recv_time_ns: int
    received: int


class _RateLimitedWarnings:
    """``log.warning`` at most once per key per interval, saying how many were suppressed."""

    def __init__(self, interval_s: float = WARNING_INTERVAL_S) -> None:
        self._interval_ns = round(interval_s * 1e9)
        self._last: dict[tuple[str, ...], tuple[int, int]] = {}
        self._lock = threading.Lock()

    def warn(self, key: tuple[str, ...], message: str, *args: object) -> None:
        now = time.monotonic_ns()
        with self._lock:
            last, suppressed = self._last.get(key, (None, 0))
            if last is not None and now - last < self._interval_ns:
                self._last[key] = (last, suppressed + 1)
                return
            self._last[key] = (now, 0)
        suffix = f" ({suppressed} more suppressed)" if suppressed else ""
        log.warning(message + suffix, *args)


def zenoh_session(app: Any) -> zenoh.Session | None:
    """The server's open Zenoh session (``app.state.ingest``), or None before it is open: the
    parts of the server that query agents (``session.get``) use this."""
    ingest = getattr(app.state, "ingest", None)
    return None if ingest is None else ingest.session


class ZenohIngest:
    """Opens the server's Zenoh router session and feeds ``registry``; :meth:`close` always."""

    def __init__(
        self, registry: DroneRegistry, listen: list[str], connect: list[str] | None = None
    ) -> None:
        self._registry = registry
        self._listen = list(listen)
        self._connect = list(connect or [])
        self._session: Any = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._lock = threading.Lock()
        self._pending: dict[str, _Pending] = {}
        self._closed = False
        self._warnings = _RateLimitedWarnings()

    @property
    def session(self) -> zenoh.Session | None:
        """The open router session (None before :meth:`open` and after :meth:`close`): other
        parts of the server query agents through it (``session.get``)."""
        return self._session

    def open(self, loop: asyncio.AbstractEventLoop) -> None:
        """Open the router session (listening on ``listen``) and declare the subscribers."""
        self._loop = loop
        config = zenoh.Config.from_json5(router_config(self._listen, self._connect))
        try:
            self._session = zenoh.open(config)
        except Exception as exc:
            first_line = (str(exc).splitlines() or [type(exc).__name__])[0]
            where = ", ".join(self._listen)
            raise StartupError(f"Zenoh could not listen on {where}: {first_line}") from exc
        try:
            self._session.declare_subscriber(all_topics_selector(), self._on_sample)
            self._session.liveliness().declare_subscriber(
                LIVELINESS_SELECTOR, self._on_liveliness, history=True
            )
        except Exception:
            self.close()
            raise
        log.info("Zenoh router listening on %s", ", ".join(self._listen))

    def close(self) -> None:
        """Close the session (idempotent); later callbacks are ignored."""
        self._closed = True
        session, self._session = self._session, None
        if session is not None:
            try:
                session.close()
            except Exception:
                log.exception("closing the Zenoh session failed")

    # -- Zenoh threads -----------------------------------------------------------------------
    def _schedule(self, callback: Any, *args: object) -> None:
        loop = self._loop
        if self._closed or loop is None:
            return
        with contextlib.suppress(RuntimeError):  # the loop closed under us: shutting down
            loop.call_soon_threadsafe(callback, *args)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            key = str(sample.key_expr)
            raw = sample.payload.to_bytes()
            recv_time_ns = time.time_ns()
            try:
                drone_id, topic = parse_topic_key(key)
            except ZenohKeyError:
                if key.split("/")[2:3] not in (["alive"], ["cmd"]):
                    self._warnings.warn(("key", key), "ignoring sample on non-TAM key %s", key)
                return
            self._registry.emit_raw(drone_id, topic, recv_time_ns, raw)
            with self._lock:
                pending = self._pending.get(key)
                if pending is not None:
                    pending.raw, pending.recv_time_ns = raw, recv_time_ns
                    pending.received += 1
                    return
                if len(self._pending) >= MAX_PENDING_KEYS:
                    self._warnings.warn(("pending",), "ingest backlog full, dropping %s", key)
                    return
                self._pending[key] = _Pending(raw, recv_time_ns, 1)
            self._schedule(self._drain, key, drone_id, topic)
        except Exception:
            log.exception("Zenoh sample callback failed")

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        try:
            parts = str(sample.key_expr).split("/")
            alive = sample.kind == zenoh.SampleKind.PUT
            if len(parts) == 3:
                self._schedule(self._set_alive, parts[1], alive, time.time_ns())
        except Exception:
            log.exception("Zenoh liveliness callback failed")

    # -- loop thread -------------------------------------------------------------------------
    def _set_alive(self, drone_id: str, alive: bool, recv_time_ns: int) -> None:
        self._registry.set_alive(drone_id, alive, recv_time_ns)

    def _drain(self, key: str, drone_id: str, topic: str) -> None:
        with self._lock:
            pending = self._pending.pop(key, None)
        if pending is None:
            return
        type_name = TOPIC_TYPES.get(topic)
        if type_name is None:
            self._malformed(drone_id, topic, pending, "unknown topic")
            return
        try:
            msg = msgs.decode(type_name, pending.raw)
            self._registry.handle_message(
                drone_id, topic, msg, pending.recv_time_ns, pending.received
            )
        except (msgs.MessageError, ValueError) as exc:
            self._malformed(drone_id, topic, pending, str(exc))

    def _malformed(self, drone_id: str, topic: str, pending: _Pending, reason: str) -> None:
        for _ in range(pending.received):
            self._registry.handle_malformed(drone_id, topic, pending.recv_time_ns)
        self._warnings.warn(
            ("malformed", drone_id, topic),
            "malformed payload from %s on %s (%d bytes): %s",
            drone_id,
            topic,
            len(pending.raw),
            reason,
        )
