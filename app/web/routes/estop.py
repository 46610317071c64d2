"""Safety and status: POST /api/estop (no token needed), POST /api/estop/clear,
GET /api/health (no token needed), GET /api/status.

``POST /api/estop`` is an ``async`` endpoint with no dependencies: FastAPI runs sync
endpoints and sync dependencies on one shared thread pool, which other traffic (a flood of
slow requests) can fill. Its first act, on the event loop, is the zero command and the latch
(``Lab.latch_estop``: no lock, no store). The bookkeeping (the latch saved for a restart,
the trial aborted and re-queued: ``Lab.estop``) runs on the lab's own E-STOP thread; the
answer waits for it at most ``SAVE_WAIT_S``, so neither the disk nor the database can
delay it longer: ``saved`` false then says the stop holds and its recording is under way.
"""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, Depends, Request

from app.lab.service import Lab
from app.web.auth import require_experimenter
from app.web.responses import CONFLICT, EXPERIMENTER
from app.web.routes.common import get_lab
from app.web.schemas import EstopOut, HealthOut
from robot_link.base import EstopSource

router = APIRouter(prefix="/api", tags=["safety"])


SAVE_WAIT_S = 0.1  # [s] the longest the answer waits for the store, the robot being stopped already


@router.post("/estop", response_model=EstopOut)
async def estop(request: Request) -> EstopOut:
    """Stop the robot now and latch; aborts a trial in progress (``aborted_trial``: the one
    that was armed, counting down or running). Open to anyone who can reach the server:
    refusing a stop for want of a token would be the wrong failure."""
    lab: Lab = request.app.state.lab
    active = lab.latch_estop(EstopSource.CONSOLE)  # zero on the link before anything can wait
    saving = asyncio.wrap_future(lab.submit_estop(EstopSource.CONSOLE))
    try:
        out = await asyncio.wait_for(asyncio.shield(saving), SAVE_WAIT_S)
    except TimeoutError:
        return EstopOut(estop=True, aborted_trial=active, saved=False,
                        detail="E-STOP latched: the robot is stopped. Its recording is still under way.")
    except Exception as exc:  # logged by the lab; the stop holds
        return EstopOut(estop=True, aborted_trial=active, saved=False,
                        detail=f"E-STOP latched: the robot is stopped. Not saved ({type(exc).__name__}).")
    return EstopOut(**{**out, "aborted_trial": active if out["aborted_trial"] is None else out["aborted_trial"]})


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
