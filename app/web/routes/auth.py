"""POST /api/login, POST /api/logout.

Both are ``async``: a wrong password's delay is awaited (``asyncio.sleep``), so 200
concurrent guesses hold no worker thread the rest of the API needs (app/web/throttle.py
has the per-client backoff and lockout). Logout also closes the session's teleop sockets.
"""

from __future__ import annotations

import asyncio
import math
import time

from fastapi import APIRouter, Depends, HTTPException, Request

from app.web.auth import TOKEN_TTL_S, bearer, require_experimenter, token_hash
from app.web.responses import EXPERIMENTER, ErrorOut
from app.web.schemas import LoginIn, LoginOut

router = APIRouter(prefix="/api", tags=["auth"])


def client_key(request: Request) -> str:
    """Whom the backoff and lockout count against: the client's address."""
    return request.client.host if request.client is not None else "unknown"


@router.post("/login", response_model=LoginOut,
             responses={401: {"model": ErrorOut, "description": "wrong password"},
                        429: {"model": ErrorOut,
                              "description": "too many wrong passwords from this client (Retry-After)"}})
async def login(body: LoginIn, request: Request) -> LoginOut:
    auth = request.app.state.auth
    client = client_key(request)
    locked = auth.guard.locked_for(client, time.monotonic())
    if locked > 0:
        wait = math.ceil(locked)
        raise HTTPException(429, f"too many wrong passwords from {client}: try again in {wait} s",
                            headers={"Retry-After": str(wait)})
    if not auth.check(body.password):
        await asyncio.sleep(auth.guard.failed(client, time.monotonic()))
        raise HTTPException(401, "wrong password")
    auth.guard.succeeded(client)
    token = await asyncio.to_thread(auth.issue)
    return LoginOut(token=token, expires_in=TOKEN_TTL_S)


@router.post("/logout", status_code=204, dependencies=[Depends(require_experimenter)], responses=EXPERIMENTER)
async def logout(request: Request) -> None:
    token = bearer(request) or ""  # (require_experimenter saw one)
    await asyncio.to_thread(request.app.state.auth.logout, token)
    request.app.state.lab.loop.teleop_release()
    await request.app.state.teleop_sockets.close_session(token_hash(token), 4401, "logged out")
