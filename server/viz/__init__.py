"""The 3D view: a quiet loopback viser server fed by the drone registry, proxied at ``/viser/``.

Use: ``create_app(settings, extensions=[viz_extension])``. Once Zenoh is open (a startup hook)
the extension starts viser on a free 127.0.0.1 port, listens to ``app.state.registry`` and moves
the drones at ``POSE_RATE_HZ``; a shutdown hook stops it. ``GET /viser/…`` (viser's client) and
``WS /viser`` need the viewer role (``server.deps.ViewerDep``; anyone in dev), so the server's
login covers the 3D view.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import typing
from collections.abc import Callable

from fastapi import FastAPI
from fastapi.params import Depends

from server.deps import ViewerDep
from server.viz.proxy import VISER_PREFIX, register_proxy
from server.viz.scene import POSE_RATE_HZ, LiveScene

log = logging.getLogger(__name__)

__all__ = ["POSE_RATE_HZ", "VISER_PREFIX", "LiveScene", "viz_extension"]


class _Running:
    """What the extension started, so the shutdown hook can undo it."""

    def __init__(self) -> None:
        self.scene: LiveScene | None = None
        self.flusher: asyncio.Task[None] | None = None
        self.remove_listener: Callable[[], None] | None = None

    def port(self) -> int:
        if self.scene is None:
            raise RuntimeError("3D view not started")
        return self.scene.port


def viz_extension(app: FastAPI) -> None:
    """Attach the 3D view to ``app`` (an extension for ``create_app``)."""
    running = _Running()
    viewer = [a for a in typing.get_args(ViewerDep) if isinstance(a, Depends)]
    register_proxy(app, running.port, viewer)

    async def start(app_: FastAPI) -> None:
        scene = await asyncio.to_thread(LiveScene)
        running.scene = scene
        app_.state.viz_scene = scene
        running.remove_listener = app_.state.registry.add_listener(scene.on_message)
        running.flusher = asyncio.create_task(_flush_forever(scene))

    async def stop(app_: FastAPI) -> None:
        if running.flusher is not None:
            running.flusher.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await running.flusher
        if running.remove_listener is not None:
            running.remove_listener()
        await app_.state.viser_proxy_close()
        if running.scene is not None:
            await asyncio.to_thread(running.scene.stop)
        running.scene = running.flusher = running.remove_listener = None

    app.state.startup_hooks.append(start)
    app.state.shutdown_hooks.append(stop)


async def _flush_forever(scene: LiveScene) -> None:
    period_s = 1.0 / POSE_RATE_HZ
    while True:
        try:
            scene.flush()
        except Exception:
            log.exception("3D view flush failed")
        await asyncio.sleep(period_s)
