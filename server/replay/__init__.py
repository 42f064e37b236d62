"""Replay of past flights in the web UI (issue #6): the same state and drawing path as live.

Use: ``create_app(settings, extensions=[viz_extension, replay_extension])`` (after the flight
library's extension, whose ``app.state.flights.path_of`` resolves flight ids).

Layers: :mod:`~server.replay.timeline` (a flight log opened: time index, poses, the map
timeline of :mod:`~server.replay.maptimeline`), :mod:`~server.replay.clock` (play/pause/speed),
:mod:`~server.replay.session` (timeline → registry → hub + scene, the live path),
:mod:`~server.replay.manager` (sessions, idle timeout) and :mod:`~server.replay.routes`.

Isolation: every replay session has its own viser server (a :class:`DroneScene` on a free
127.0.0.1 port), proxied under the server's login at ``/viser-replay/<session>/``. viser's
per-client scene handles would need the page's iframe to be mapped to a viser client id, which
the page cannot learn reliably (reconnects make new clients); a server per session makes the
iframe URL the whole mapping. Several pages replay different flights (or the same one) without
touching each other or the live view, whose scene and registry are never fed from a log. A
session is closed by ``DELETE /api/replay/<id>`` (the page's "back to live"), or when no page
has been connected to it for :data:`~server.replay.manager.IDLE_TIMEOUT_S`.
"""

from __future__ import annotations

import typing

from fastapi import FastAPI
from fastapi.params import Depends

from server.deps import ViewerDep
from server.replay.errors import ReplayError, SessionNotFound
from server.replay.library import flight_path
from server.replay.manager import ReplayManager
from server.replay.routes import VISER_REPLAY_PREFIX, router
from server.replay.session import ReplaySession
from server.replay.timeline import FlightTimeline
from server.viz.proxy import register_session_proxy

__all__ = [
    "FlightTimeline",
    "ReplayError",
    "ReplayManager",
    "ReplaySession",
    "SessionNotFound",
    "replay_extension",
]


def replay_extension(app: FastAPI) -> None:
    """Attach replay to ``app`` (an extension for ``create_app``); ``app.state.replay``."""
    library = getattr(app.state, "flights", None)  # refined flights replay with refined poses
    manager = ReplayManager(lambda flight_id: flight_path(app, flight_id), refined=library)
    app.state.replay = manager
    app.include_router(router)
    viewer = [a for a in typing.get_args(ViewerDep) if isinstance(a, Depends)]
    close_proxy = register_session_proxy(
        app, VISER_REPLAY_PREFIX, lambda key: manager.get(key).scene.port, viewer
    )

    async def start(app_: FastAPI) -> None:
        manager.start_reaper()

    async def stop(app_: FastAPI) -> None:
        await manager.close_all()
        await close_proxy()

    app.state.startup_hooks.append(start)
    app.state.shutdown_hooks.append(stop)
