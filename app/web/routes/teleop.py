"""Teleop: WebSocket /ws/teleop?token= (protocol in app/web/routes/telemetry.py), POST /api/teleop/stop,
and POST /api/teleop/put-back (the emulator's robot back on the start mark)."""

from __future__ import annotations

import asyncio
import json
import math

from fastapi import APIRouter, Depends, WebSocket, WebSocketDisconnect

from app.lab.service import Lab
from app.web.auth import require_experimenter
from app.web.responses import EXPERIMENTER
from app.web.routes.common import get_lab
from app.web.routes.telemetry import ws_auth

router = APIRouter(tags=["teleop"])


def parse_teleop(text: str) -> tuple[float, float, bool]:
    """(v, omega, deadman) from one client message; ValueError names the bad field."""
    try:
        msg = json.loads(text)
    except json.JSONDecodeError:
        raise ValueError("message: not JSON") from None
    if not isinstance(msg, dict):
        raise ValueError("message: expected an object {deadman, v, omega}")
    deadman = msg.get("deadman")
    if not isinstance(deadman, bool):
        raise ValueError("deadman: expected true or false")
    out = []
    for name in ("v", "omega"):
        x = msg.get(name, 0.0)
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise ValueError(f"{name}: expected a finite number")
        out.append(float(x))
    return out[0], out[1], deadman


@router.websocket("/ws/teleop")
async def teleop_ws(websocket: WebSocket) -> None:
    await websocket.accept()
    verdict = await asyncio.to_thread(ws_auth, websocket)
    if verdict != "experimenter":
        await websocket.close(code=int(verdict), reason="experimenter token required")
        return
    lab: Lab = websocket.app.state.lab
    limits = {"v": lab.loop.limits.teleop_v_max, "omega": lab.loop.limits.teleop_omega_max}
    try:
        while True:
            text = await websocket.receive_text()
            try:
                v, omega, deadman = parse_teleop(text)
            except ValueError as exc:
                lab.loop.teleop_release()
                await websocket.send_json({"type": "teleop", "ok": False, "reason": str(exc),
                                           "limits": limits})
                continue
            reason = lab.teleop(v, omega, deadman)
            await websocket.send_json({"type": "teleop", "ok": reason is None, "reason": reason,
                                       "limits": limits})
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        lab.loop.teleop_release()  # a lost connection stops the robot at once


@router.post("/api/teleop/stop", dependencies=[Depends(require_experimenter)], responses=EXPERIMENTER)
def teleop_stop(lab: Lab = Depends(get_lab)) -> dict:
    lab.loop.teleop_release()
    return {"teleop": False}


@router.post("/api/teleop/put-back", dependencies=[Depends(require_experimenter)])
def put_back(lab: Lab = Depends(get_lab)) -> dict:
    """Put the robot back on the start mark through the emulator's reset (``pedsafe emulate``
    only; 409 with the reason on a real robot or while a trial is armed or running)."""
    return lab.put_back()
