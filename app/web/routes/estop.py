"""Safety and status: POST /api/estop (no token needed), POST /api/estop/clear,
GET /api/health (no token needed), GET /api/status."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from app.lab.service import Lab
from app.web.auth import require_experimenter
from app.web.responses import CONFLICT, EXPERIMENTER
from app.web.routes.common import get_lab
from app.web.schemas import EstopOut, HealthOut
from robot_link.base import EstopSource

router = APIRouter(prefix="/api", tags=["safety"])


@router.post("/estop", response_model=EstopOut)
def estop(lab: Lab = Depends(get_lab)) -> EstopOut:
    """Stop the robot now and latch; aborts a trial in progress. Open to anyone who can reach
    the server: refusing a stop for want of a token would be the wrong failure."""
    return EstopOut(**lab.estop(EstopSource.CONSOLE))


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
