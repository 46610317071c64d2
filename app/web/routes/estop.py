"""Safety and status: POST /api/estop (no token needed), GET /api/estop (how else to reach
it), POST /api/estop/clear, GET /api/health (no token needed), GET /api/status.

``POST /api/estop`` is an ``async`` endpoint with no dependencies: FastAPI runs sync
endpoints and sync dependencies on one shared thread pool, which other traffic (a flood of
slow requests) can fill. Its first act, on the event loop, is the zero command and the latch
(``Lab.latch_estop``: no lock, no store). The bookkeeping (the latch saved for a restart,
the trial aborted and re-queued: ``Lab.estop``) runs on the lab's own E-STOP thread; the
answer waits for it at most ``SAVE_WAIT_S``, so neither the disk nor the database can
delay it longer: ``saved`` false then says the stop holds and its recording is under way.
The same press is also served on a port and event loop of its own
(app/web/estop_listener.py), which the console uses beside this one.
"""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, Depends, Query, Request

from app.lab.service import Lab
from app.web.auth import require_experimenter
from app.web.responses import CONFLICT, EXPERIMENTER
from app.web.routes.common import get_lab
from app.web.schemas import EstopInfo, EstopOut, HealthOut
from robot_link.base import EstopSource

router = APIRouter(prefix="/api", tags=["safety"])


# [s] the longest the answer waits for the store (an idle SQLite commit takes a few ms); the
# robot is stopped already, and ``saved`` false says the record is still under way.
SAVE_WAIT_S = 0.03


PRESS_MAX = 64  # characters of a press id kept; a longer one is ignored, never refused


async def press(lab: Lab, press_id: str | None = None) -> EstopOut:
    """The E-STOP, on whichever event loop calls it: zero and latch first, then the record,
    awaited at most ``SAVE_WAIT_S``. ``press_id``: the console's id of one press, which it
    sends by two routes at once; recorded once (``Lab.submit_estop``)."""
    if press_id is not None and len(press_id) > PRESS_MAX:
        press_id = None
    if press_id is not None and lab.estop_press_cleared(press_id):
        # The same press by the slower route, after the experimenter cleared it: not a new stop.
        return EstopOut(estop=lab.loop.estop_latched, saved=True,
                        detail="this press was handled already, and its E-STOP cleared since")
    active = lab.latch_estop(EstopSource.CONSOLE)  # zero on the link before anything can wait
    try:
        saving = asyncio.wrap_future(lab.submit_estop(EstopSource.CONSOLE, press_id))
        out = await asyncio.wait_for(asyncio.shield(saving), SAVE_WAIT_S)
    except TimeoutError:
        return EstopOut(estop=True, aborted_trial=active, saved=False,
                        detail="E-STOP latched: the robot is stopped. Its recording is still under way.")
    except Exception as exc:  # logged by the lab (or it is shutting down); the stop holds
        return EstopOut(estop=True, aborted_trial=active, saved=False,
                        detail=f"E-STOP latched: the robot is stopped. Not saved ({type(exc).__name__}).")
    return EstopOut(**{**out, "aborted_trial": active if out["aborted_trial"] is None else out["aborted_trial"]})


@router.post("/estop", response_model=EstopOut)
async def estop(request: Request,
                press_id: str | None = Query(None, alias="press",
                                             description="the console's id of this press (up to "
                                                         f"{PRESS_MAX} characters; a longer one is "
                                                         "ignored): sent by two routes, recorded once")
                ) -> EstopOut:
    """Stop the robot now and latch; aborts a trial in progress (``aborted_trial``: the one
    that was armed, counting down or running). Open to anyone who can reach the server:
    refusing a stop for want of a token would be the wrong failure."""
    return await press(request.app.state.lab, press_id)


@router.get("/estop", response_model=EstopInfo)
def estop_info(request: Request) -> EstopInfo:
    """Whether the E-STOP is latched, and the port of its own listener (``direct_port``;
    null without one): pages fetch it once and press there too. No token needed."""
    listener = getattr(request.app.state, "estop_listener", None)
    return EstopInfo(estop=request.app.state.lab.loop.estop_latched,
                     direct_port=None if listener is None else listener.port)


@router.post("/estop/clear", response_model=EstopOut, dependencies=[Depends(require_experimenter)],
             responses={**EXPERIMENTER, **CONFLICT})
def clear(lab: Lab = Depends(get_lab)) -> EstopOut:
    return EstopOut(**lab.clear_estop())


@router.get("/health", response_model=HealthOut)
def health(lab: Lab = Depends(get_lab)) -> HealthOut:
    s = lab.status()
    h = s["health"]
    return HealthOut(ok=h["ok"] and not s["estop"] and s["loop_alive"], mode=s["mode"], estop=s["estop"],
                     estop_reason=s["estop_reason"], link=h, loop=s["loop"], loop_alive=s["loop_alive"],
                     time_scale=s["time_scale"], simulated=s["simulated"],
                     trial=None if s["trial"] is None else {"id": s["trial"]["id"],
                                                            "phase": s["trial"]["phase"]})


@router.get("/status", dependencies=[Depends(require_experimenter)], responses=EXPERIMENTER)
def status(lab: Lab = Depends(get_lab)) -> dict:
    """Everything the console header shows: mode, E-STOP, teleop, the active trial with its
    countdown, link health, loop timing."""
    return lab.status()
