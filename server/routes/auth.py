"""Login (DESIGN §8): ``POST /api/login``, ``POST /api/logout``, ``GET /api/me``,
``POST /api/logout-all`` (operator: voids every session)."""

from __future__ import annotations

import time

from fastapi import APIRouter, HTTPException, Response, status
from pydantic import BaseModel, Field

from server.auth import SESSION_COOKIE, SESSION_TTL_S, Role
from server.deps import OperatorDep, RoleDep, SessionsDep

MAX_PASSWORD_CHARS = 1024

router = APIRouter(prefix="/api")


class LoginRequest(BaseModel):
    password: str = Field(max_length=MAX_PASSWORD_CHARS)


class MeResponse(BaseModel):
    role: Role | None


@router.post("/login")
async def login(body: LoginRequest, sessions: SessionsDep, response: Response) -> MeResponse:
    role = sessions.login(body.password)
    if role is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "wrong password")
    response.set_cookie(
        SESSION_COOKIE,
        sessions.token(role, time.time()),
        max_age=SESSION_TTL_S,
        httponly=True,
        samesite="strict",
    )
    return MeResponse(role=role)


@router.post("/logout")
async def logout(response: Response) -> MeResponse:
    response.delete_cookie(SESSION_COOKIE, httponly=True, samesite="strict")
    return MeResponse(role=None)


@router.get("/me")
async def me(role: RoleDep) -> MeResponse:
    return MeResponse(role=role)


@router.post("/logout-all")
async def logout_all(_: OperatorDep, sessions: SessionsDep, response: Response) -> MeResponse:
    sessions.logout_all()
    response.delete_cookie(SESSION_COOKIE, httponly=True, samesite="strict")
    return MeResponse(role=None)
