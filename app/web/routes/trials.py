"""Trials: GET /api/trials[?participant_id=], GET /api/trials/{id}, its series file, and
POST /api/trials/{id}/arm | disarm | start | abort | invalid | repeat-now."""

from __future__ import annotations

from fastapi import APIRouter, Body, Depends, HTTPException
from fastapi.responses import FileResponse, Response

from app.lab.service import Lab
from app.store.rows import TrialRow
from app.web.auth import require_experimenter
from app.web.responses import BINARY, CONFLICT, EXPERIMENTER, NOT_FOUND
from app.web.routes.common import OptionalRowId, RowId, blinded, get_lab, trial_out
from app.web.schemas import AbortIn, InvalidIn, StartOut, TrialOut

router = APIRouter(prefix="/api", tags=["trials"], dependencies=[Depends(require_experimenter)],
                   responses={**EXPERIMENTER, **NOT_FOUND})


@router.get("/trials", response_model=list[TrialOut])
def list_trials(participant_id: OptionalRowId = None, lab: Lab = Depends(get_lab)) -> list[TrialOut]:
    if participant_id is not None:
        lab.store.participant(participant_id)  # 404 for an unknown participant
    b = blinded(lab)
    return [trial_out(t, b, lab.recordings_dir) for t in lab.store.trials(participant_id)]


@router.get("/trials/{tid}", response_model=TrialOut)
def get_trial(tid: RowId, lab: Lab = Depends(get_lab)) -> TrialOut:
    return trial_out(lab.trial(tid), blinded(lab), lab.recordings_dir)


def file_stem(tr: TrialRow) -> str:
    """A download's name as a person reads the trial: participant and "k of n" (a re-run keeps
    its id too, as it shares its "k of n" with the trial it replaces); as static/js/schedule.js."""
    rerun = f"-rerun-{tr.id}" if tr.requeued_from else ""
    return f"{tr.participant_code}-trial-{tr.k}-of-{tr.n}{rerun}"


@router.get("/trials/{tid}/series.npz", response_class=FileResponse, responses=BINARY)
def get_series(tid: RowId, lab: Lab = Depends(get_lab)) -> FileResponse:
    tr = lab.store.trial(tid)
    if not tr.series_path:
        raise HTTPException(404, f"trial {tid} has no recorded time series")
    return FileResponse(lab.store.data_dir / tr.series_path, media_type="application/octet-stream",
                        filename=f"{file_stem(tr)}.npz")


@router.get("/trials/{tid}/trial.mcap", response_class=Response,
            responses={200: {"content": {"application/x-mcap": {}}, "description": "the trial as MCAP"}})
def get_mcap(tid: RowId, lab: Lab = Depends(get_lab)) -> Response:
    """The trial as ROS 2 messages in MCAP (robot_link.bags.mcap_export), for Foxglove."""
    from app.lab.mcap import trial_mcap

    data = trial_mcap(lab.store, tid, blinded(lab))
    if data is None:
        raise HTTPException(404, f"trial {tid} has no recorded time series")
    return Response(data, media_type="application/x-mcap",
                    headers={"Content-Disposition": f'attachment; filename="trial-{tid}.mcap"'})


@router.get("/trials/{tid}/recording.rrd", response_class=FileResponse, responses=BINARY)
def get_recording(tid: RowId, lab: Lab = Depends(get_lab)) -> FileResponse:
    """The trial's rerun recording (open with ``rerun FILE`` or ``pedsafe replay``)."""
    tr = lab.store.trial(tid)  # 404 for an unknown trial
    path = lab.recordings_dir / f"{tr.file_stem}.rrd" if lab.recordings_dir is not None else None
    if path is None or not path.is_file():
        raise HTTPException(404, f"trial {tid} has no rerun recording (the server records "
                                 "them unless started with --no-rerun)")
    return FileResponse(path, media_type="application/octet-stream", filename=f"{file_stem(tr)}.rrd")


@router.get("/trials/{tid}/events")
def get_events(tid: RowId, lab: Lab = Depends(get_lab)) -> list[dict]:
    """The trial's audit log: arm, start, running, finish/abort, rating, invalid ... with times."""
    lab.store.trial(tid)
    return lab.store.events(tid)


@router.post("/trials/{tid}/arm", response_model=TrialOut, responses=CONFLICT)
def arm(tid: RowId, lab: Lab = Depends(get_lab)) -> TrialOut:
    """Reset the (simulated) world to the start, check the link, and hold the robot ready."""
    lab.arm(tid)
    return trial_out(lab.trial(tid), blinded(lab), lab.recordings_dir)


@router.post("/trials/{tid}/disarm", response_model=TrialOut, responses=CONFLICT)
def disarm(tid: RowId, lab: Lab = Depends(get_lab)) -> TrialOut:
    lab.disarm(tid)
    return trial_out(lab.trial(tid), blinded(lab), lab.recordings_dir)


@router.post("/trials/{tid}/start", response_model=StartOut, responses=CONFLICT)
def start(tid: RowId, lab: Lab = Depends(get_lab)) -> StartOut:
    """Accept the start; the trial runs after the returned countdown (pedestrian released then)."""
    tr, countdown = lab.start(tid)
    return StartOut(trial=trial_out(tr, blinded(lab), lab.recordings_dir), countdown_s=countdown)


@router.post("/trials/{tid}/abort", response_model=TrialOut, responses=CONFLICT)
def abort(tid: RowId, body: AbortIn | None = Body(None), lab: Lab = Depends(get_lab)) -> TrialOut:
    """Stop the trial now; it is kept as ``aborted`` and a replacement is appended."""
    lab.abort(tid, (body or AbortIn()).reason)
    return trial_out(lab.trial(tid), blinded(lab), lab.recordings_dir)


@router.post("/trials/{tid}/repeat-now", response_model=TrialOut, responses=CONFLICT)
def repeat_now(tid: RowId, lab: Lab = Depends(get_lab)) -> TrialOut:
    """Move the replacement of an aborted/interrupted (or invalid and re-queued) trial from the
    end of the schedule to the participant's next trial, keeping the round together; returns
    the replacement."""
    out = lab.repeat_now(tid)
    return trial_out(lab.trial(out.id), blinded(lab), lab.recordings_dir)


@router.post("/trials/{tid}/invalid", response_model=TrialOut, responses=CONFLICT)
def invalid(tid: RowId, body: InvalidIn, lab: Lab = Depends(get_lab)) -> TrialOut:
    """Keep a finished/rated trial out of the statistics, with the reason (optionally re-queued)."""
    lab.invalid(tid, body.reason, body.requeue)
    return trial_out(lab.trial(tid), blinded(lab), lab.recordings_dir)
