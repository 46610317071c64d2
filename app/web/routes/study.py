"""GET/PUT /api/study: variants, repeats, parameters per variant, blinding."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request

from app.lab.service import Lab
from app.web.auth import require_experimenter
from app.web.responses import CONFLICT, EXPERIMENTER
from app.web.routes.common import get_lab
from app.web.schemas import StudyIn, StudyOut

router = APIRouter(prefix="/api", tags=["study"], dependencies=[Depends(require_experimenter)],
                   responses=EXPERIMENTER)


def study_out(lab: Lab) -> StudyOut:
    st = lab.store.study()
    s = st["settings"]
    n_participants = len(lab.store.participants())
    return StudyOut(variants=s["variants"], repeats=s["repeats"], params=s["params"],
                    blinded=s["blinded"], scenario=s["scenario"], timeout_s=s["timeout_s"],
                    goal_radius=s["goal_radius"], navigators=s.get("navigators") or {},
                    codes=None if s["blinded"] else st["codes"],
                    letters=sorted(st["codes"].values()), frozen=st["frozen"],
                    simulated=st["simulated"] or lab.simulated, participants=n_participants,
                    trials_per_participant=len(s["variants"]) * s["repeats"])


@router.get("/study", response_model=StudyOut)
def get_study(lab: Lab = Depends(get_lab)) -> StudyOut:
    return study_out(lab)


@router.put("/study", response_model=StudyOut, responses=CONFLICT)
def put_study(body: StudyIn, request: Request, lab: Lab = Depends(get_lab)) -> StudyOut:
    """Change the settings (only ``blinded`` once frozen). Unblinding is written to the audit
    log (``unblind``: when, by the experimenter's login, from which address)."""
    changes = body.model_dump(exclude_none=True, mode="json")
    with lab.lock:
        was_blinded = lab.store.study()["settings"]["blinded"]
        lab.store.update_study(changes)
        if was_blinded and changes.get("blinded") is False:
            lab.store.log("unblind", None, {"by": "experimenter",
                                            "from": request.client.host if request.client else None})
    return study_out(lab)
