"""``WS /ws``: a snapshot on connect, then live pose/status/online/offline events
(shapes in :mod:`server.live`). Needs the viewer role (anyone in dev)."""

from __future__ import annotations

import asyncio
import contextlib

from fastapi import APIRouter, WebSocket, WebSocketDisconnect, status

from server.auth import Role, allows
from server.deps import connection_role
from server.live import LiveHub

router = APIRouter()


async def _send(websocket: WebSocket, hub: LiveHub) -> None:
    feed, snapshot = hub.connect()
    try:
        await websocket.send_json(snapshot)
        while True:
            for event in await feed.next_batch():
                await websocket.send_json(event)
    finally:
        hub.disconnect(feed)


async def _drain_incoming(websocket: WebSocket) -> None:
    with contextlib.suppress(WebSocketDisconnect):
        while True:
            await websocket.receive_text()


@router.websocket("/ws")
async def live_events(websocket: WebSocket) -> None:
    if not allows(connection_role(websocket), Role.VIEWER):
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason="login required")
        return
    await websocket.accept()
    hub: LiveHub = websocket.app.state.live_hub
    sender = asyncio.create_task(_send(websocket, hub))
    receiver = asyncio.create_task(_drain_incoming(websocket))
    try:
        await asyncio.wait({sender, receiver}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in (sender, receiver):
            task.cancel()
        for task in (sender, receiver):
            with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect, RuntimeError):
                await task
