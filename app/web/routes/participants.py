"""POST/GET /api/participants, GET /api/participants/{id}, POST /api/participants/{id}/withdraw."""

from __future__ import annotations

from fastapi import APIRouter, Body, Depends, Request

from app.lab.service import Lab
from app.web.auth import require_experimenter
from app.web.responses import CONFLICT, EXPERIMENTER, NOT_FOUND
from app.web.routes.common import RowId, blinded, get_lab, participant_out, schedule
from app.web.schemas import ParticipantCreated, ParticipantDetail, ParticipantIn, ParticipantOut, WithdrawIn

router = APIRouter(prefix="/api", tags=["participants"], dependencies=[Depends(require_experimenter)],
                   responses=EXPERIMENTER)


@router.post("/participants", status_code=201, response_model=ParticipantCreated, responses=CONFLICT)
def create(body: ParticipantIn, request: Request, lab: Lab = Depends(get_lab)) -> ParticipantCreated:
    with lab.lock:
        p = lab.store.add_participant(body.model_dump())
    trials = lab.store.trials(p.id)
    out = participant_out(request, p, trials)
    return ParticipantCreated(participant=out, schedule=schedule(trials, blinded(lab)),
                              survey_token=p.survey_token, survey_url=out.survey_url)


@router.get("/participants", response_model=list[ParticipantOut])
def list_all(request: Request, lab: Lab = Depends(get_lab)) -> list[ParticipantOut]:
    trials = lab.store.trials()
    gone = lab.store.withdrawn()
    return [participant_out(request, p, [t for t in trials if t.participant_id == p.id], p.id in gone)
            for p in lab.store.participants()]


@router.get("/participants/{pid}", response_model=ParticipantDetail, responses=NOT_FOUND)
def get_one(pid: RowId, request: Request, lab: Lab = Depends(get_lab)) -> ParticipantDetail:
    p = lab.store.participant(pid)
    trials = lab.store.trials(pid)
    return ParticipantDetail(participant=participant_out(request, p, trials, pid in lab.store.withdrawn()),
                             schedule=schedule(trials, blinded(lab)))


@router.post("/participants/{pid}/withdraw", response_model=ParticipantOut, responses={**NOT_FOUND, **CONFLICT})
def withdraw(pid: RowId, request: Request, body: WithdrawIn | None = Body(None),
             lab: Lab = Depends(get_lab)) -> ParticipantOut:
    """The participant withdraws: kept (trials, audit log) but out of the statistics, never
    armed or surveyed again; 409 while one of their trials is armed or running."""
    lab.withdraw(pid, (body or WithdrawIn()).reason)
    return participant_out(request, lab.store.participant(pid), lab.store.trials(pid), True)
