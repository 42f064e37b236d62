"""The viser client and its websocket, proxied through the FastAPI app under ``/viser/``.

viser listens on 127.0.0.1 only; the browser reaches it through the server's own port and login.
The viser web client derives its websocket URL from ``window.location`` (``http://h/viser/`` →
``ws://h/viser``, query and trailing slash dropped) and offers the subprotocol
``viser-v<version>``; the proxy accepts the browser's socket with the subprotocol viser chose and
forwards frames both ways unchanged.

:func:`register_session_proxy` does the same for many viser servers, one per id, under
``<prefix>/<id>/`` (the replay sessions: ``/viser-replay/<session>/``); an unknown id is a 404.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Awaitable, Callable, MutableMapping, Sequence
from typing import Any, cast

import httpx
import websockets
from fastapi import FastAPI, Request, WebSocket, WebSocketDisconnect
from fastapi.params import Depends
from fastapi.responses import RedirectResponse, Response
from websockets.asyncio.client import ClientConnection, connect
from websockets.typing import Subprotocol

log = logging.getLogger(__name__)

VISER_PREFIX = "/viser"
UPSTREAM_TIMEOUT_S = 5.0
MAX_FRAME_BYTES = 64 * 1024 * 1024
"""viser allows 50 MB frames (large meshes, renders); stay above that."""
_INTERNAL_ERROR_CLOSE = 1011
_POLICY_VIOLATION_CLOSE = 1008
_PASSED_HEADERS = ("content-type", "cache-control", "last-modified", "etag")


def _close_code(code: int | None) -> int:
    """A close code the browser side may send (1005/1006 are reserved for 'none received')."""
    if code is None or code in (1005, 1006, 1015) or not 1000 <= code < 5000:
        return 1000
    return code


def register_proxy(
    app: FastAPI,
    viser_port: Callable[[], int],
    dependencies: Sequence[Depends] = (),
) -> None:
    """Add ``GET /viser/{path}`` (viser's static client) and ``WS /viser`` to ``app``."""
    deps = list(dependencies)
    http_clients: dict[str, httpx.AsyncClient] = {}

    def http_client() -> httpx.AsyncClient:
        client = http_clients.get("c")
        if client is None:
            client = httpx.AsyncClient(timeout=UPSTREAM_TIMEOUT_S)
            http_clients["c"] = client
        return client

    @app.get(VISER_PREFIX, include_in_schema=False, dependencies=deps)
    async def viser_root() -> RedirectResponse:
        return RedirectResponse(VISER_PREFIX + "/")

    @app.get(VISER_PREFIX + "/{path:path}", include_in_schema=False, dependencies=deps)
    async def viser_static(path: str, request: Request) -> Response:
        url = f"http://127.0.0.1:{viser_port()}/{path}"
        try:
            upstream = await http_client().get(url)
        except httpx.HTTPError as exc:
            log.warning("viser proxy: %s unreachable: %s", url, exc)
            return Response(
                '{"detail": "3D view not available"}', 503, media_type="application/json"
            )
        headers = {k: v for k, v in upstream.headers.items() if k.lower() in _PASSED_HEADERS}
        return Response(upstream.content, upstream.status_code, headers=headers)

    @app.websocket(VISER_PREFIX, dependencies=deps)
    async def viser_socket(websocket: WebSocket) -> None:
        await proxy_websocket(websocket, f"ws://127.0.0.1:{viser_port()}/")

    @app.websocket(VISER_PREFIX + "/", dependencies=deps)
    async def viser_socket_slash(websocket: WebSocket) -> None:
        await proxy_websocket(websocket, f"ws://127.0.0.1:{viser_port()}/")

    async def close_http_client() -> None:
        client = http_clients.pop("c", None)
        if client is not None:
            await client.aclose()

    app.state.viser_proxy_close = close_http_client


def register_session_proxy(
    app: FastAPI,
    prefix: str,
    port_of: Callable[[str], int],
    dependencies: Sequence[Depends] = (),
) -> Callable[[], Awaitable[None]]:
    """``GET <prefix>/<id>/{path}`` and ``WS <prefix>/<id>`` to the viser server on
    ``port_of(id)`` (which raises ``LookupError`` for an unknown id: 404 / websocket refused).
    Returns the coroutine function that closes the proxy's HTTP client (call it at shutdown)."""
    deps = list(dependencies)
    clients: dict[str, httpx.AsyncClient] = {}

    def not_found() -> Response:
        return Response('{"detail": "no such 3D view"}', 404, media_type="application/json")

    @app.get(prefix + "/{key}", include_in_schema=False, dependencies=deps)
    async def session_root(key: str) -> Response:
        try:
            port_of(key)
        except LookupError:
            return not_found()
        return RedirectResponse(f"{prefix}/{key}/")

    @app.get(prefix + "/{key}/{path:path}", include_in_schema=False, dependencies=deps)
    async def session_static(key: str, path: str) -> Response:
        try:
            port = port_of(key)
        except LookupError:
            return not_found()
        client = clients.get("c")
        if client is None:
            client = clients["c"] = httpx.AsyncClient(timeout=UPSTREAM_TIMEOUT_S)
        try:
            upstream = await client.get(f"http://127.0.0.1:{port}/{path}")
        except httpx.HTTPError as exc:
            log.warning("viser proxy: %s/%s unreachable: %s", prefix, key, exc)
            return Response(
                '{"detail": "3D view not available"}', 503, media_type="application/json"
            )
        headers = {k: v for k, v in upstream.headers.items() if k.lower() in _PASSED_HEADERS}
        return Response(upstream.content, upstream.status_code, headers=headers)

    async def session_socket(websocket: WebSocket, key: str) -> None:
        try:
            port = port_of(key)
        except LookupError:
            await websocket.close(code=_POLICY_VIOLATION_CLOSE)
            return
        await proxy_websocket(websocket, f"ws://127.0.0.1:{port}/")

    app.add_api_websocket_route(prefix + "/{key}", session_socket, dependencies=deps)
    app.add_api_websocket_route(prefix + "/{key}/", session_socket, dependencies=deps)

    async def close() -> None:
        client = clients.pop("c", None)
        if client is not None:
            await client.aclose()

    return close


async def proxy_websocket(websocket: WebSocket, upstream_url: str) -> None:
    """Join a browser websocket to ``upstream_url`` with the same subprotocol, until either ends."""
    offered = [Subprotocol(p) for p in websocket.scope.get("subprotocols", [])]
    try:
        upstream = await connect(
            upstream_url,
            subprotocols=offered or None,
            max_size=MAX_FRAME_BYTES,
            compression=None,
            open_timeout=UPSTREAM_TIMEOUT_S,
        )
    except (OSError, TimeoutError, websockets.exceptions.WebSocketException) as exc:
        log.warning("viser proxy: cannot reach %s: %s", upstream_url, exc)
        await websocket.close(code=_INTERNAL_ERROR_CLOSE)
        return
    await websocket.accept(subprotocol=upstream.subprotocol)
    to_viser = asyncio.create_task(_browser_to_viser(websocket, upstream))
    to_browser = asyncio.create_task(_viser_to_browser(upstream, websocket))
    try:
        await asyncio.wait({to_viser, to_browser}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in (to_viser, to_browser):
            task.cancel()
        for task in (to_viser, to_browser):
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        await upstream.close()
        with contextlib.suppress(RuntimeError, WebSocketDisconnect):
            await websocket.close(code=_close_code(upstream.close_code))


async def _browser_to_viser(websocket: WebSocket, upstream: ClientConnection) -> None:
    while True:
        message: MutableMapping[str, Any] = await websocket.receive()
        if message["type"] == "websocket.disconnect":
            return
        data = message.get("bytes")
        if data is not None:
            await upstream.send(cast(bytes, data))
        elif message.get("text") is not None:
            await upstream.send(cast(str, message["text"]))


async def _viser_to_browser(upstream: ClientConnection, websocket: WebSocket) -> None:
    with contextlib.suppress(websockets.exceptions.ConnectionClosed):
        async for frame in upstream:
            if isinstance(frame, bytes):
                await websocket.send_bytes(frame)
            else:
                await websocket.send_text(frame)
