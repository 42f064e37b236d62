"""Drone profiles (the YAML a drone flies with, :mod:`agent.profile`) for the operator:
``GET /api/drones/{id}/profile`` (JSON: ``drone_id``, ``hash``, ``yaml``) and ``.../profile.yaml``
from the live agent (``cmd/info``); ``GET /api/flights/{id}/profile.yaml`` (in
:mod:`server.routes.flights`) from a flight's log."""

from __future__ import annotations

import json
from typing import Any

from fastapi import APIRouter, HTTPException, Request, status
from fastapi.responses import Response

from agent.profile import PROFILE_METADATA, ProfileError, profile_from_record
from server.calibration import link
from server.calibration.errors import CalibrationServerError
from server.deps import RegistryDep, ViewerDep
from server.routes.drones import get_drone_state

__all__ = ["PROFILE_METADATA", "profile_response", "router"]

router = APIRouter(prefix="/api/drones")


def profile_response(record: dict[str, str] | None, filename: str) -> Response:
    """A ``profile`` record as a YAML download (``X-Profile-Hash``: its SHA-256); 404 without."""
    text = (record or {}).get("yaml")
    if not text:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "no drone profile was recorded")
    return Response(
        text,
        media_type="application/yaml",
        headers={
            "Content-Disposition": f'attachment; filename="{filename}"',
            "X-Profile-Hash": (record or {}).get("hash", ""),
        },
    )


async def _live_record(drone_id: str, request: Request, registry: RegistryDep) -> dict[str, str]:
    state = get_drone_state(drone_id, registry)
    if not state.online:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, f"drone {state.id} is offline")
    try:
        info = json.loads(await link.query(request.app, state.id, "info"))
    except CalibrationServerError as exc:
        raise HTTPException(exc.status_code, str(exc)) from None
    except ValueError:
        raise HTTPException(status.HTTP_502_BAD_GATEWAY, "the agent's info is not JSON") from None
    record = {"yaml": info.get("profile_yaml"), "hash": info.get("profile_hash")}
    if not isinstance(record["yaml"], str) or not isinstance(record["hash"], str):
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"drone {state.id} sent no profile")
    try:
        profile_from_record(record, f"drone {state.id}")
    except ProfileError as exc:
        raise HTTPException(status.HTTP_502_BAD_GATEWAY, str(exc)) from None
    return {"yaml": record["yaml"], "hash": record["hash"], "drone_id": state.id}


@router.get("/{drone_id}/profile")
async def get_profile(
    drone_id: str, request: Request, registry: RegistryDep, _: ViewerDep
) -> dict[str, Any]:
    """The profile the drone flies now (with the zero angle in force)."""
    return await _live_record(drone_id, request, registry)


@router.get("/{drone_id}/profile.yaml")
async def get_profile_yaml(
    drone_id: str, request: Request, registry: RegistryDep, _: ViewerDep
) -> Response:
    record = await _live_record(drone_id, request, registry)
    return profile_response(record, f"{record['drone_id']}.profile.yaml")
