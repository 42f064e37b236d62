"""Live events for the websocket clients: one bounded feed per client, fed by the registry.

Per client and drone, the latest pose waits in one slot (latest wins) and is sent at most
:data:`POSE_RATE_HZ` times a second; the latest status of each drone waits in its own slot, and
online/offline events in a short bounded queue, and those go out before poses, so a flood of poses
never starves status. Event shapes (JSON)::

    {"type": "snapshot", "drones": [<drone as in GET /api/drones>, ...]}
    {"type": "pose", "drone": id, "last_seen": s, "pose": {"t", "position", "orientation_wxyz",
     "frame"}}
    {"type": "status", "drone": id, "last_seen": s, "status": {name: {"level", "message", ...}}}
    {"type": "online" | "offline", "drone": id, "last_seen": s}
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections import deque
from typing import Any

from server.state import EVENT_OFFLINE, EVENT_ONLINE, DroneRegistry
from server.views import drone_json, pose_json
from shared.topics import TOPIC_TAM_POSE, TOPIC_TAM_STATUS

POSE_RATE_HZ = 10.0
"""Pose events per drone per client, at most."""
MAX_LINK_EVENTS = 256
"""Online/offline events waiting per client; the oldest are dropped beyond."""

Event = dict[str, Any]


class ClientFeed:
    """The events waiting for one websocket client (loop thread only)."""

    def __init__(self, pose_rate_hz: float = POSE_RATE_HZ) -> None:
        self._pose_interval_s = 1.0 / pose_rate_hz
        self._poses: dict[str, Event] = {}
        self._statuses: dict[str, Event] = {}
        self._links: deque[Event] = deque(maxlen=MAX_LINK_EVENTS)
        self._last_pose_s: dict[str, float] = {}
        self._wake = asyncio.Event()

    def push(self, event: Event) -> None:
        kind, drone = event["type"], event["drone"]
        if kind == "pose":
            self._poses[drone] = event
        elif kind == "status":
            self._statuses[drone] = event
        else:
            self._links.append(event)
        self._wake.set()

    def pending(self) -> int:
        """Events waiting (bounded by drones × 2 + :data:`MAX_LINK_EVENTS`)."""
        return len(self._poses) + len(self._statuses) + len(self._links)

    async def next_batch(self) -> list[Event]:
        """Wait until something may be sent; link events, then statuses, then due poses."""
        while True:
            self._wake.clear()
            batch: list[Event] = list(self._links)
            self._links.clear()
            batch.extend(self._statuses.values())
            self._statuses.clear()
            now = time.monotonic()
            wait_s: float | None = None
            for drone in list(self._poses):
                due = self._last_pose_s.get(drone, -1e9) + self._pose_interval_s
                if now >= due:
                    batch.append(self._poses.pop(drone))
                    self._last_pose_s[drone] = now
                else:
                    wait_s = due - now if wait_s is None else min(wait_s, due - now)
            if batch:
                return batch
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._wake.wait(), timeout=wait_s)


class LiveHub:
    """Turns registry updates into events for every connected :class:`ClientFeed`."""

    def __init__(self, registry: DroneRegistry) -> None:
        self._registry = registry
        self._feeds: set[ClientFeed] = set()
        self._remove = registry.add_listener(self._on_update)

    def close(self) -> None:
        self._remove()
        self._feeds.clear()

    def connect(self) -> tuple[ClientFeed, Event]:
        """A new client's feed and the snapshot to send it first."""
        feed = ClientFeed()
        self._feeds.add(feed)
        drones = [drone_json(s) for s in self._registry.snapshot()]
        snapshot = {"type": "snapshot", "drones": drones}
        return feed, snapshot

    def disconnect(self, feed: ClientFeed) -> None:
        self._feeds.discard(feed)

    @property
    def clients(self) -> int:
        return len(self._feeds)

    def _on_update(self, drone_id: str, topic: str, msg: Any) -> None:
        if not self._feeds:
            return
        state = self._registry.drone(drone_id)
        if state is None:
            return
        event: Event = {"drone": drone_id, "last_seen": state.last_seen}
        if topic == TOPIC_TAM_POSE:
            event.update(type="pose", pose=pose_json(state.pose))
        elif topic == TOPIC_TAM_STATUS:
            event.update(type="status", status=state.status)
        elif topic in (EVENT_ONLINE, EVENT_OFFLINE):
            event.update(type=topic)
        else:
            return
        for feed in self._feeds:
            feed.push(event)
