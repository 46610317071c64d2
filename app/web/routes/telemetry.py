"""Live telemetry WebSocket, ``/ws/telemetry?token=<experimenter token>[&hz=20]``.

The server sends one JSON text message per period (``hz``: default 20, 1..50;
throttled from the 50 Hz loop; the latest tick each time)::

    {"type": "tick",
     "t": float,                 # trial time [s] while running, else the link's clock
     "mode": "idle" | "trial" | "teleop" | "stopped",
     "estop": bool, "teleop": bool, "simulated": bool,
     "put_back": bool,           # POST /api/teleop/put-back can work (the emulator is the robot)
     "trial": {"id": int, "state": "armed" | "countdown" | "running",
               "elapsed": float, "countdown_s": float | null} | null,
     "robot": {"x", "y", "theta", "v", "omega"},          # [m], [rad], [m/s], [rad/s]
     "goal": [x, y],
     "peds": [[x, y, vx, vy], ...],                        # tracked pedestrians, world frame
     "walls": [[[x0, y0], [x1, y1]], ...],
     "forces": {"des": [fx, fy], "soc": [[fx, fy], ...],   # [N]; null unless a trial runs
                "bnd": [[fx, fy], ...], "total": [fx, fy]} | null,
     "s": float | null,                                    # crowding sum S [N]
     "pttc": [float | null, ...],                          # per pedestrian [s]; null = not approaching
     "dist": float | null,                                 # nearest pedestrian, centre to centre [m]
     "cmd": {"v": float, "omega": float},                  # the command sent
     "health": {"ok", "link_up", "estop", "odom_age", "perception_age", "reasons": [str],
                "battery_voltage"},
     "loop": {"period_p50_ms", "period_p99_ms", "compute_p50_ms", "compute_p99_ms",
              "jitter_p99_ms", "nominal_period_ms", "ticks", "overruns"},
     "latency": {"latency_n", "sample_to_cmd_p50_ms", "sample_to_cmd_p99_ms",   # real robot only:
                 "arrival_to_cmd_p50_ms", "arrival_to_cmd_p99_ms"} | null,      # ZenohLink.latency()
     "realtime": {"priority": int, "threads": [str],      # robot.toml [realtime] or serve --realtime,
                  "refused": str | null} | null,          # priority 0 = off (robot_link/realtime.py)
     "storage": {"ok": bool, "error": str | null,          # a refused commit (app/lab/commits.py)
                 "pending": [{"trial_id", "what"}], "unsaved_series": [int],
                 "free_bytes": int | null, "min_free_bytes": int} | null}

JSON has no inf/NaN: every non-finite number is sent as null. Before the first
tick the server sends {"type": "waiting"}. A bad token gets the socket closed with
code 4401 (unknown token) or 4403 (survey token).

Teleop WebSocket, ``/ws/teleop?token=<experimenter token>`` (see app/web/routes/teleop.py):
the client sends ``{"deadman": bool, "v": float, "omega": float, "t": float}`` at ~20 Hz
([m/s], [rad/s]; clamped by the server to the teleop limits; ``t`` the send time [ms] on
the client's clock, required while the deadman is held). The robot moves only while
``deadman`` is true and messages keep coming: it stops on ``deadman: false``, 150 ms after
the *sending* of the last message (a message that waited in a queue is stale), and when the
socket closes. At most 50 messages/s per client are acted on (the rest are dropped
unanswered); a binary frame closes the socket (1003), and so does the session's end (4401:
logout or an expired token). The server answers
every message with ``{"type": "teleop", "ok": bool, "reason": str | null,
"limits": {"v": float, "omega": float}}`` (``ok`` false: refused, e.g. E-STOP
latched or a trial armed; ``reason`` says why). ``POST /api/teleop/stop`` stops
teleop from anywhere.
"""

from __future__ import annotations

import asyncio
import json
import time
from typing import Any

import numpy as np
from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from app.common.finite import finite_or_none
from app.control.link_status import health_dict, link_latency, link_realtime
from app.control.pacing import Metronome
from app.control.ticks import TickRecord
from app.lab.service import Lab

router = APIRouter(tags=["telemetry"])


def _num(x: Any, nd: int = 4) -> float | None:
    v = finite_or_none(x)
    return None if v is None else round(v, nd)


def _vec(a: Any) -> Any:
    """Nested lists of rounded finite floats, None for non-finite."""
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 0:
        return _num(arr)
    return [_vec(x) for x in arr]


def telemetry_message(rec: TickRecord | None, status: dict[str, Any], loop_stats: dict[str, Any],
                      simulated: bool, latency: dict[str, Any] | None = None,
                      realtime: dict[str, Any] | None = None,
                      storage: dict[str, Any] | None = None) -> dict[str, Any]:
    """The JSON-safe tick message (format in the module docstring)."""
    if rec is None:
        return {"type": "waiting"}
    o = rec.obs
    r = o.robot
    ped_pos = np.asarray(o.ped_pos, float).reshape(-1, 2)
    ped_vel = np.asarray(o.ped_vel, float).reshape(-1, 2)
    nav = rec.nav
    trial = status.get("trial")
    dist = None
    if ped_pos.shape[0]:
        dist = _num(np.min(np.hypot(*(ped_pos - np.array([r.x, r.y])).T)))
    return {
        "type": "tick",
        "t": _num(rec.t),
        "mode": rec.mode,
        "estop": bool(status.get("estop")),
        "teleop": bool(status.get("teleop")),
        "simulated": simulated,
        "trial": None if trial is None else {
            "id": trial["id"], "state": trial["phase"], "elapsed": _num(trial["elapsed"]),
            "countdown_s": None if trial["countdown_s"] is None else _num(trial["countdown_s"])},
        "robot": {"x": _num(r.x), "y": _num(r.y), "theta": _num(r.theta), "v": _num(r.v),
                  "omega": _num(r.omega)},
        "goal": _vec(o.goal),
        "peds": _vec(np.hstack([ped_pos, ped_vel])) if ped_pos.shape[0] else [],
        "walls": _vec(np.asarray(o.walls, float).reshape(-1, 2, 2)),
        "forces": None if nav is None else {
            "des": _vec(nav.f_des), "soc": _vec(np.asarray(nav.f_soc).reshape(-1, 2)),
            "bnd": _vec(np.asarray(nav.f_bnd).reshape(-1, 2)), "total": _vec(nav.force)},
        "s": None if nav is None else _num(nav.s),
        "pttc": [] if nav is None else _vec(np.asarray(nav.pttc).reshape(-1)),
        "dist": dist,
        "cmd": {"v": _num(rec.v_cmd), "omega": _num(rec.omega_cmd)},
        "health": health_dict(rec.health),
        "loop": loop_stats,
        "latency": latency,
        "realtime": realtime,
        "storage": storage,
    }


def ws_auth(websocket: WebSocket) -> str:
    """"experimenter", or the close code to refuse with (as a str)."""
    who = websocket.app.state.auth.who(websocket.query_params.get("token"))
    if who is None:
        return "4401"
    if who[0] != "experimenter":
        return "4403"
    return "experimenter"


@router.websocket("/ws/telemetry")
async def telemetry(websocket: WebSocket) -> None:
    await websocket.accept()
    verdict = await asyncio.to_thread(ws_auth, websocket)
    if verdict != "experimenter":
        await websocket.close(code=int(verdict), reason="experimenter token required")
        return
    try:
        hz = min(50.0, max(1.0, float(websocket.query_params.get("hz", 20))))
    except ValueError:
        hz = 20.0
    lab: Lab = websocket.app.state.lab
    beat = Metronome(1.0 / hz)
    try:
        while True:
            msg = telemetry_message(lab.loop.latest, lab.loop.status(), lab.loop.stats.snapshot(),
                                    lab.simulated, link_latency(lab.link), link_realtime(lab.link),
                                    lab.storage_status())
            if msg["type"] == "tick":
                msg["put_back"] = lab.can_put_back()
            await websocket.send_text(json.dumps(msg, allow_nan=False))
            await asyncio.sleep(beat.wait(time.monotonic()))
    except (WebSocketDisconnect, RuntimeError):
        return
