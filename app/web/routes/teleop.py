"""Teleop: WebSocket /ws/teleop?token= (protocol in app/web/routes/telemetry.py) POST /api/teleop/stop and
POST /api/teleop/put-back (the emulator's robot back on the start mark).

What keeps one socket from driving the robot, or holding up the E-STOP, longer than its
sender means to (app/control/pacing.py, app/web/throttle.py):

* the deadman counts from each message's send time ``t`` (the client's clock, mapped onto
  ours by ``SendClock``), not its arrival: messages that queued up behind a flood are stale
  and cannot keep the robot moving after the sender stopped;
* at most ``RATE_HZ`` messages per second per session (``BURST`` at once) are acted on;
  the rest are dropped unanswered. Per session, not per address: every client on the
  robot's own computer has the loopback address, and a runaway tab must not eat the rate
  of the experimenter's console;
* the handler yields to the event loop after every message, so a socket whose messages
  are already buffered cannot starve the rest of the server (the E-STOP among them);
* the socket is closed (4401) when its session ends: logout, or a token that expired;
* a binary frame closes it (1003) with the reason.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import time
from collections import defaultdict

from fastapi import APIRouter, Depends, WebSocket, WebSocketDisconnect

from app.control.pacing import SendClock, TokenBucket
from app.lab.service import Lab
from app.web.auth import require_experimenter, token_hash
from app.web.responses import CONFLICT, EXPERIMENTER
from app.web.routes.common import get_lab
from app.web.routes.telemetry import ws_auth

router = APIRouter(tags=["teleop"])

RATE_HZ = 50.0  # 2.5 times the console's 20 Hz
BURST = 25.0
SESSION_CHECK_S = 1.0  # how often an open socket re-checks that its token is still valid


class TeleopSockets:
    """The open teleop sockets and the rate bucket of each session (token hash); used from
    the event loop only."""

    def __init__(self) -> None:
        self._by_session: dict[str, set[WebSocket]] = defaultdict(set)
        self._buckets: dict[str, TokenBucket] = {}

    def add(self, session: str, ws: WebSocket) -> None:
        self._by_session[session].add(ws)

    def discard(self, session: str, ws: WebSocket) -> None:
        socks = self._by_session.get(session)
        if socks is not None:
            socks.discard(ws)
            if not socks:
                del self._by_session[session]

    def bucket(self, session: str) -> TokenBucket:
        b = self._buckets.get(session)
        if b is None:
            if len(self._buckets) > 1000:  # sessions are few; bound it anyway
                self._buckets.clear()
            b = self._buckets[session] = TokenBucket(RATE_HZ, BURST)
        return b

    async def close_session(self, session: str, code: int, reason: str) -> None:
        self._buckets.pop(session, None)
        for ws in list(self._by_session.pop(session, ())):
            with contextlib.suppress(RuntimeError):  # closed already
                await ws.close(code=code, reason=reason)


def parse_teleop(text: str) -> tuple[float, float, bool, float | None]:
    """(v, omega, deadman, t) from one client message; ValueError names the bad field.

    ``t``: the send time [ms] on the client's clock (a page's ``performance.timeOrigin +
    performance.now()``), required while the deadman is held."""
    try:
        msg = json.loads(text)
    except json.JSONDecodeError:
        raise ValueError("message: not JSON") from None
    if not isinstance(msg, dict):
        raise ValueError("message: expected an object {deadman, v, omega, t}")
    deadman = msg.get("deadman")
    if not isinstance(deadman, bool):
        raise ValueError("deadman: expected true or false")
    out = []
    for name in ("v", "omega"):
        x = msg.get(name, 0.0)
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise ValueError(f"{name}: expected a finite number")
        out.append(float(x))
    t = msg.get("t")
    if t is not None and (isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t)):
        raise ValueError("t: expected the send time [ms], a finite number")
    if deadman and t is None:
        raise ValueError("t: the send time [ms] is required while the deadman is held")
    return out[0], out[1], deadman, None if t is None else float(t) / 1e3


@router.websocket("/ws/teleop")
async def teleop_ws(websocket: WebSocket) -> None:
    await websocket.accept()
    verdict = await asyncio.to_thread(ws_auth, websocket)
    if verdict != "experimenter":
        await websocket.close(code=int(verdict), reason="experimenter token required")
        return
    lab: Lab = websocket.app.state.lab
    sockets: TeleopSockets = websocket.app.state.teleop_sockets
    token = websocket.query_params.get("token") or ""
    session = token_hash(token)
    sockets.add(session, websocket)
    bucket = sockets.bucket(session)
    clock = SendClock()
    limits = {"v": lab.loop.limits.teleop_v_max, "omega": lab.loop.limits.teleop_omega_max}
    checked = time.monotonic()
    try:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return
            arrival = time.monotonic()
            text = message.get("text")
            if text is None:
                lab.loop.teleop_release()
                await websocket.close(code=1003, reason="teleop messages are JSON text, not binary")
                return
            if arrival - checked > SESSION_CHECK_S:
                checked = arrival
                if await asyncio.to_thread(ws_auth, websocket) != "experimenter":
                    lab.loop.teleop_release()
                    await websocket.close(code=4401, reason="session ended: log in again")
                    return
            if not bucket.take(arrival):
                await asyncio.sleep(0)  # over the rate: dropped, unanswered
                continue
            try:
                v, omega, deadman, sent = parse_teleop(text)
            except ValueError as exc:
                lab.loop.teleop_release()
                await websocket.send_json({"type": "teleop", "ok": False, "reason": str(exc),
                                           "limits": limits})
                continue
            age = 0.0 if sent is None else arrival - clock.local(sent, arrival)
            reason = lab.teleop(v, omega, deadman, age)
            if reason is None and deadman and not lab.loop.teleop_held:
                reason = f"stale: sent {age * 1e3:.0f} ms ago"
            await websocket.send_json({"type": "teleop", "ok": reason is None, "reason": reason,
                                       "limits": limits})
            await asyncio.sleep(0)  # let the rest of the server (the E-STOP) run between messages
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        sockets.discard(session, websocket)
        lab.loop.teleop_release()  # a lost connection stops the robot at once


@router.post("/api/teleop/stop", dependencies=[Depends(require_experimenter)], responses=EXPERIMENTER)
def teleop_stop(lab: Lab = Depends(get_lab)) -> dict:
    lab.loop.teleop_release()
    return {"teleop": False}


@router.post("/api/teleop/put-back", dependencies=[Depends(require_experimenter)],
             responses={**EXPERIMENTER, **CONFLICT})
def put_back(lab: Lab = Depends(get_lab)) -> dict:
    """Put the robot back on the start mark through the emulator's reset (``pedsafe emulate``
    only; 409 with the reason on a real robot or while a trial is armed or running)."""
    return lab.put_back()
