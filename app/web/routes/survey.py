"""The participant's survey: GET /api/survey/current, POST /api/trials/{id}/survey.

Both take the participant's survey token (``Authorization: Bearer`` or ``?token=``)
and never reveal the variant or its code: only "Trial k of n".
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException

from app.lab.service import Lab
from app.store.rows import ParticipantRow
from app.study.protocol import TrialState
from app.web.auth import require_participant
from app.web.responses import CONFLICT, NOT_FOUND, PARTICIPANT
from app.web.routes.common import RowId, get_lab
from app.web.schemas import SurveyCurrent, SurveyDone, SurveyIn, SurveyTrial

router = APIRouter(prefix="/api", tags=["survey"], responses=PARTICIPANT)


@router.get("/survey/current", response_model=SurveyCurrent)
def current(participant: ParticipantRow = Depends(require_participant), lab: Lab = Depends(get_lab)) -> SurveyCurrent:
    trials = lab.store.trials(participant.id)
    if participant.id in lab.store.withdrawn():  # nothing more is asked of them
        trials = [t for t in trials if t.state == TrialState.RATED]
    pending = [t for t in trials if t.state == TrialState.FINISHED]
    left = [t for t in trials if t.state in (TrialState.SCHEDULED, TrialState.ARMED, TrialState.RUNNING)]
    total = trials[0].n if trials else 0
    rated = sum(1 for t in trials if t.state == TrialState.RATED)
    if pending:
        t = pending[0]
        return SurveyCurrent(participant_code=participant.code, status="rate", rated=rated, total=total,
                             trial=SurveyTrial(id=t.id, k=t.k, n=t.n))
    return SurveyCurrent(participant_code=participant.code, status="wait" if left else "done",
                         trial=None, rated=rated, total=total)


@router.post("/trials/{tid}/survey", response_model=SurveyDone, status_code=201,
             responses={**NOT_FOUND, **CONFLICT})
def submit(tid: RowId, body: SurveyIn, participant: ParticipantRow = Depends(require_participant),
           lab: Lab = Depends(get_lab)) -> SurveyDone:
    """One submission per finished trial of this participant (409 when rated or not finished)."""
    tr = lab.store.trial(tid)
    if tr.participant_id != participant.id:
        raise HTTPException(403, "this survey token belongs to another participant")
    if participant.id in lab.store.withdrawn():
        raise HTTPException(409, "you have withdrawn from the study: nothing more is recorded")
    out = lab.rate(tid, body.model_dump(), simulated=False)
    return SurveyDone(ok=True, trial_id=tid, k=out.k, n=out.n)
