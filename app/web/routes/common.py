"""Shared helpers of the routers: the lab from the request, dict -> response model views."""

from __future__ import annotations

import socket
from pathlib import Path
from typing import Annotated, Any

from fastapi import Path as PathParam
from fastapi import Query, Request

from app.lab.service import Lab
from app.study.protocol import visible_variant
from app.web.auth import is_loopback
from app.web.schemas import ParticipantOut, ScheduleItem, TrialOut, finite

# Database ids are SQL BIGINTs: a larger path id is a 422 naming it, not a 500.
RowId = Annotated[int, PathParam(ge=1, le=2**63 - 1)]
OptionalRowId = Annotated[int | None, Query(ge=1, le=2**63 - 1)]


def get_lab(request: Request) -> Lab:
    return request.app.state.lab


def blinded(lab: Lab) -> bool:
    return bool(lab.store.study()["settings"]["blinded"])


# The response models validate from the store's trial and participant records: their fields
# are named once, in app/web/schemas.py; only what is computed or hidden is written here.

def trial_out(tr: dict[str, Any], is_blinded: bool, recordings: Path | None = None) -> TrialOut:
    """``recordings``: the folder of per-trial rerun files, if the server records them."""
    return TrialOut.model_validate({
        **tr, **tr["counter"], "variant": visible_variant(tr["variant"], is_blinded),
        "metrics": finite(tr["metrics"]), "has_series": bool(tr["series_path"]),
        "has_recording": recordings is not None and (recordings / f"{tr['file_stem']}.rrd").is_file(),
        "simulated": bool(tr["simulated"]), "live": tr.get("live"), "storage_error": tr.get("storage_error")})


def schedule(trials: list[dict[str, Any]], is_blinded: bool) -> list[ScheduleItem]:
    return [ScheduleItem.model_validate({**t, **t["counter"], "trial_id": t["id"],
                                         "variant": visible_variant(t["variant"], is_blinded)})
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


def participant_out(request: Request, p: dict[str, Any], trials: list[dict[str, Any]],
                    withdrawn: bool = False) -> ParticipantOut:
    nxt = next((t["id"] for t in trials if t["state"] == "scheduled"), None)
    total = trials[0]["counter"]["n"] if trials else 0
    done = sum(1 for t in trials if t["state"] in ("finished", "rated", "invalid"))
    return ParticipantOut.model_validate({**p, "survey_url": survey_url(request, p["survey_token"]),
                                          "done": done, "total": total, "next_trial_id": nxt,
                                          "withdrawn": withdrawn})
