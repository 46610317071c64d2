"""POST /api/login, POST /api/logout."""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException, Request

from app.web.auth import TOKEN_TTL_S, bearer, require_experimenter
from app.web.responses import EXPERIMENTER, ErrorOut
from app.web.schemas import LoginIn, LoginOut

router = APIRouter(prefix="/api", tags=["auth"])


@router.post("/login", response_model=LoginOut, responses={401: {"model": ErrorOut,
                                                                  "description": "wrong password"}})
def login(body: LoginIn, request: Request) -> LoginOut:
    token = request.app.state.auth.login(body.password)
    if token is None:
        raise HTTPException(401, "wrong password")
    return LoginOut(token=token, expires_in=TOKEN_TTL_S)


@router.post("/logout", status_code=204, dependencies=[Depends(require_experimenter)], responses=EXPERIMENTER)
def logout(request: Request) -> None:
    request.app.state.auth.logout(bearer(request))
