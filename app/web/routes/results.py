"""Results: GET /api/results (app.analysis.paper_stats), GET /api/results/figure.{svg|png|pdf}?keys=,
GET /api/export/trials.csv (every trial: participant, order, variant, state, metrics, ratings)."""

from __future__ import annotations

import csv
import io
import math
from datetime import UTC, datetime
from typing import Any

from fastapi import APIRouter, Depends, HTTPException, Query
from fastapi.responses import Response

from app.lab.service import Lab
from app.web.auth import require_experimenter
from app.web.routes.common import blinded, get_lab

router = APIRouter(prefix="/api", tags=["results"], dependencies=[Depends(require_experimenter)])

METRIC_COLUMNS = ("T_p", "v_vic", "D_min", "D_lat", "rho_max", "path_length", "duration",
                  "min_wall_clearance", "time_in_personal_zone", "passed", "t_pass")
RATING_COLUMNS = ("comfort", "smoothness", "distance", "speed")
# The columns of GET /api/export/trials.csv, one row per trial (`pedsafe score` writes them too).
CSV_COLUMNS = ("trial_id", "participant_code", "participant_index", "age", "gender", "experience",
               "trust", "order", "round", "k", "n", "variant_code", "variant", "state", "reason",
               "end_reason", "requeued_from", "replaced_by", "started_at", "ended_at", "simulated",
               *METRIC_COLUMNS, *RATING_COLUMNS)
MEDIA = {"svg": "image/svg+xml", "png": "image/png", "pdf": "application/pdf"}


EXCLUDE_SIMULATED = Query(None, description="leave out trials run on a simulated robot (the simulator or "
                                                "pedsafe emulate) or with simulated participants; default: "
                                                "yes for a real study, no for a simulated one")


def provenance(lab: Lab) -> dict[int, str]:
    """Each trial's origin by id: ``"simulated_people"`` (a simulated participant, as from
    ``pedsafe demo``: simulated ratings too), ``"simulated_robot"`` (a person rated it on the
    tablet, but the robot was the simulator or the emulator), ``"real"``, or ``"not_run"``
    (scheduled or armed: the robot it runs on is known once it starts), or ``"withdrawn"`` (the
    participant withdrew: out of the statistics, whatever the filter)."""
    sim_study = lab.store.study()["simulated"]
    people = {p["id"]: bool(p["simulated"]) for p in lab.store.participants()}
    gone = lab.store.withdrawn()
    return {t["id"]: "withdrawn" if t["participant_id"] in gone else
            "simulated_people" if people.get(t["participant_id"]) else
            "not_run" if t["state"] in ("scheduled", "armed") else
            "simulated_robot" if t["simulated"] or sim_study else "real" for t in lab.store.trials()}


def excluding(lab: Lab, exclude_simulated: bool | None) -> bool:
    """Whether simulated trials are left out: as asked, else for a real study only (one that is
    neither a simulated campaign nor run on a simulated robot now, as GET /api/study says)."""
    if exclude_simulated is not None:
        return exclude_simulated
    return not (lab.store.study()["simulated"] or lab.simulated)


def stats_trials(lab: Lab, exclude_simulated: bool = False) -> list[dict[str, Any]]:
    """The trials as app.analysis.paper_stats / app.analysis.figures take them; only letter codes
    while blinded; without the simulated ones (``provenance`` not real) if ``exclude_simulated``."""
    b = blinded(lab)
    origin = provenance(lab)
    return [{"participant_code": t["participant_code"], "order": t["index"],
             "variant": None if b else t["variant"], "variant_code": t["variant_code"],
             "state": t["state"], "metrics": t["metrics"], "ratings": t["ratings"],
             "simulated": origin[t["id"]].startswith("simulated")} for t in lab.store.trials()
            if origin[t["id"]] != "withdrawn" and not (exclude_simulated and origin[t["id"]].startswith("simulated"))]


@router.get("/results")
def results(exclude_simulated: bool | None = EXCLUDE_SIMULATED, lab: Lab = Depends(get_lab)) -> dict:
    """Per-variant summaries, Table II (Mann–Whitney U, rank-biserial r), Cronbach's α,
    item correlations; JSON-safe (see app.analysis.paper_stats). ``provenance``: how many
    trials had simulated participants, how many real people with a simulated robot, how many
    were real, and whether the simulated ones are left out."""
    from app.analysis.paper_stats import compute_results

    exclude = excluding(lab, exclude_simulated)
    out = compute_results(stats_trials(lab, exclude))
    origin = list(provenance(lab).values())
    out["provenance"] = {k: origin.count(k) for k in ("simulated_people", "simulated_robot", "real", "withdrawn")} | {
        "exclude_simulated": exclude, "default_exclude": excluding(lab, None)}
    return out


@router.get("/results/figure.{fmt}")
def figure(fmt: str, keys: str = Query("metrics", description="metrics | ratings | all | k1,k2,..."),
           exclude_simulated: bool | None = EXCLUDE_SIMULATED, lab: Lab = Depends(get_lab)) -> Response:
    from app.analysis.figures import FORMATS, results_figure

    if fmt not in FORMATS:
        raise HTTPException(404, f"no figure format {fmt!r} (one of {', '.join(FORMATS)})")
    sel: str | list[str] = keys if keys in ("metrics", "ratings", "all") else \
        [k.strip() for k in keys.split(",") if k.strip()]
    try:
        data = results_figure(stats_trials(lab, excluding(lab, exclude_simulated)), sel, fmt=fmt)
    except ValueError as exc:
        raise HTTPException(422, f"keys: {exc}") from None
    return Response(data, media_type=MEDIA[fmt],
                    headers={"Content-Disposition": f'inline; filename="pedsafe-{keys}.{fmt}"'})


def iso_time(t: float | None) -> str:
    return "" if t is None else datetime.fromtimestamp(t, UTC).isoformat(timespec="seconds")


def csv_cell(v: Any) -> Any:
    """A value as the CSV export writes it: "" for None, 0/1 for bools, nan/inf spelled out."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return int(v)
    if isinstance(v, float) and not math.isfinite(v):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    return v


@router.get("/export/trials.csv")
def export_csv(lab: Lab = Depends(get_lab)) -> Response:
    b = blinded(lab)
    sim_study = lab.store.study()["simulated"]
    people = {p["id"]: p for p in lab.store.participants()}
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for t in lab.store.trials():
        p = people[t["participant_id"]]
        m = t["metrics"] or {}
        r = t["ratings"] or {}
        w.writerow([t["id"], t["participant_code"], p["index"], p["age"], p["gender"], p["experience"],
                    p["trust"], t["index"], t["round"], t["counter"]["k"], t["counter"]["n"],
                    t["variant_code"], "" if b else t["variant"], t["state"], csv_cell(t["reason"]),
                    csv_cell(t["end_reason"]), csv_cell(t["requeued_from"]), csv_cell(t["replaced_by"]),
                    iso_time(t["started_at"]), iso_time(t["ended_at"]),
                    int(bool(t["simulated"] or p["simulated"] or sim_study)),
                    *[csv_cell(m.get(k)) for k in METRIC_COLUMNS], *[csv_cell(r.get(k)) for k in RATING_COLUMNS]])
    name = "pedsafe-trials-simulated.csv" if sim_study else "pedsafe-trials.csv"
    return Response(buf.getvalue(), media_type="text/csv",
                    headers={"Content-Disposition": f'attachment; filename="{name}"'})
