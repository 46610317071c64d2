"""Shared helpers of the routers: the lab from the request, store record -> response model views."""

from __future__ import annotations

import socket
from pathlib import Path
from typing import Annotated

from fastapi import Path as PathParam
from fastapi import Query, Request

from app.lab.service import Lab
from app.store.rows import ParticipantRow, TrialRow
from app.study.protocol import TrialState, visible_variant
from app.web.auth import is_loopback
from app.web.schemas import ParticipantOut, ScheduleItem, TrialOut, finite

# Database ids are SQL BIGINTs: a larger path id is a 422 naming it, not a 500.
RowId = Annotated[int, PathParam(ge=1, le=2**63 - 1)]
OptionalRowId = Annotated[int | None, Query(ge=1, le=2**63 - 1)]


def get_lab(request: Request) -> Lab:
    return request.app.state.lab


def blinded(lab: Lab) -> bool:
    return bool(lab.store.study()["settings"]["blinded"])


# The response models read the store's trial and participant records (FromRow): their fields
# are named once, in app/web/schemas.py; only what is computed or hidden is written here.

def trial_out(tr: TrialRow, is_blinded: bool, recordings: Path | None = None) -> TrialOut:
    """``recordings``: the folder of per-trial rerun files, if the server records them."""
    return TrialOut.from_row(tr, variant=visible_variant(tr.variant, is_blinded), metrics=finite(tr.metrics),
                             has_recording=recordings is not None and (recordings / f"{tr.file_stem}.rrd").is_file())


def schedule(trials: list[TrialRow], is_blinded: bool) -> list[ScheduleItem]:
    return [ScheduleItem.from_row(t, trial_id=t.id, variant=visible_variant(t.variant, is_blinded))
            for t in trials]


def survey_url(request: Request, token: str) -> str:
    """The participant's page. A console opened on the server's own machine (127.0.0.1) while
    the server listens on the network gets a link the tablet can reach."""
    base = str(request.base_url).rstrip("/")
    cfg = getattr(request.app.state, "config", None)
    if cfg is not None and is_loopback(request.url.hostname or "") and not is_loopback(cfg.host):
        host = socket.gethostname() if cfg.host in ("0.0.0.0", "::") else cfg.host
        base = f"{request.url.scheme}://{host}:{request.url.port or cfg.port}"
    return f"{base}/survey.html?token={token}"


def participant_out(request: Request, p: ParticipantRow, trials: list[TrialRow],
                    withdrawn: bool = False) -> ParticipantOut:
    nxt = next((t.id for t in trials if t.state == TrialState.SCHEDULED), None)
    total = trials[0].n if trials else 0
    done = sum(1 for t in trials if t.state in (TrialState.FINISHED, TrialState.RATED, TrialState.INVALID))
    return ParticipantOut.from_row(p, survey_url=survey_url(request, p.survey_token),
                                   done=done, total=total, next_trial_id=nxt, withdrawn=withdrawn)
