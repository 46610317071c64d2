"""Shared helpers of the routers: the lab from the request, dict -> response model views."""

from __future__ import annotations

import socket
from pathlib import Path
from typing import Annotated, Any

from fastapi import Path as PathParam
from fastapi import Query, Request

from app.lab.service import Lab
from app.web.auth import is_loopback
from app.web.schemas import ParticipantOut, ScheduleItem, TrialOut, finite

# Database ids are SQL BIGINTs: a larger path id is a 422 naming it, not a 500.
RowId = Annotated[int, PathParam(ge=1, le=2**63 - 1)]
OptionalRowId = Annotated[int | None, Query(ge=1, le=2**63 - 1)]


def get_lab(request: Request) -> Lab:
    return request.app.state.lab


def blinded(lab: Lab) -> bool:
    return bool(lab.store.study()["settings"]["blinded"])


def trial_out(tr: dict[str, Any], is_blinded: bool, recordings: Path | None = None) -> TrialOut:
    """``recordings``: the folder of per-trial rerun files, if the server records them."""
    return TrialOut(
        id=tr["id"], participant_id=tr["participant_id"], participant_code=tr["participant_code"],
        index=tr["index"], round=tr["round"], k=tr["counter"]["k"], n=tr["counter"]["n"],
        variant_code=tr["variant_code"], variant=None if is_blinded else tr["variant"],
        state=tr["state"], reason=tr["reason"], end_reason=tr["end_reason"],
        requeued_from=tr["requeued_from"], replaced_by=tr["replaced_by"], armed_at=tr["armed_at"],
        started_at=tr["started_at"], ended_at=tr["ended_at"], metrics=finite(tr["metrics"]),
        metrics_error=tr["metrics_error"], ratings=tr["ratings"],
        has_series=bool(tr["series_path"]),
        has_recording=recordings is not None and (recordings / f"{tr['file_stem']}.rrd").is_file(),
        simulated=bool(tr["simulated"]), live=tr.get("live"), storage_error=tr.get("storage_error"))


def schedule(trials: list[dict[str, Any]], is_blinded: bool) -> list[ScheduleItem]:
    return [ScheduleItem(trial_id=t["id"], index=t["index"], round=t["round"], k=t["counter"]["k"],
                         n=t["counter"]["n"], variant_code=t["variant_code"],
                         variant=None if is_blinded else t["variant"], state=t["state"],
                         requeued_from=t["requeued_from"]) for t in trials]


def survey_url(request: Request, token: str) -> str:
    """The participant's page. A console opened on the server's own machine (127.0.0.1) while
    the server listens on the network gets a link the tablet can reach."""
    base = str(request.base_url).rstrip("/")
    cfg = getattr(request.app.state, "config", None)
    if cfg is not None and is_loopback(request.url.hostname or "") and not is_loopback(cfg.host):
        host = socket.gethostname() if cfg.host in ("0.0.0.0", "::") else cfg.host
        base = f"{request.url.scheme}://{host}:{request.url.port or cfg.port}"
    return f"{base}/survey.html?token={token}"


def participant_out(request: Request, p: dict[str, Any], trials: list[dict[str, Any]],
                    withdrawn: bool = False) -> ParticipantOut:
    nxt = next((t["id"] for t in trials if t["state"] == "scheduled"), None)
    total = trials[0]["counter"]["n"] if trials else 0
    done = sum(1 for t in trials if t["state"] in ("finished", "rated", "invalid"))
    return ParticipantOut(**{k: p[k] for k in ("id", "index", "code", "age", "gender", "experience",
                                               "trust", "consent", "simulated", "created_at",
                                               "survey_token")},
                          survey_url=survey_url(request, p["survey_token"]), done=done, total=total,
                          next_trial_id=nxt, withdrawn=withdrawn)
