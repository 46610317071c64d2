"""Results: GET /api/results (the repeated-measures analysis, app.analysis.analyze, under
``analysis``; the paper's pooled Table II and the rest of app.analysis.paper_stats beside it),
GET /api/results/figure.{svg|png|pdf}?keys=, GET /api/results/figure/{kind}.{fmt} (participant
lines, interaction plot, Likert bars), GET /api/export/analysis.{json|csv|tex},
GET /api/export/trials.csv (every trial: participant, order, variant, state, metrics, ratings).

The analysis fits a dozen models, so it is kept per app for as long as the trials it
was computed from are unchanged (``AnalysisCache``)."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import threading
from datetime import UTC, datetime
from typing import Any

import anyio
import anyio.to_thread
from fastapi import APIRouter, Depends, HTTPException, Query, Request
from fastapi.responses import Response

from app.lab.service import Lab
from app.study.protocol import visible_variant
from app.web.auth import require_experimenter
from app.web.responses import EXPERIMENTER, NOT_FOUND
from app.web.routes.common import blinded, get_lab

router = APIRouter(prefix="/api", tags=["results"], dependencies=[Depends(require_experimenter)],
                   responses=EXPERIMENTER)

METRIC_COLUMNS = ("T_p", "v_vic", "D_min", "D_lat", "rho_max", "path_length", "duration",
                  "min_wall_clearance", "time_in_personal_zone", "passed", "t_pass")
RATING_COLUMNS = ("comfort", "smoothness", "distance", "speed")
# The columns of GET /api/export/trials.csv, one row per trial (`pedsafe score` writes them too).
CSV_COLUMNS = ("trial_id", "participant_code", "participant_index", "age", "gender", "experience",
               "trust", "order", "round", "k", "n", "variant_code", "variant", "state", "reason",
               "end_reason", "requeued_from", "replaced_by", "started_at", "ended_at", "simulated",
               *METRIC_COLUMNS, *RATING_COLUMNS)
MEDIA = {"svg": "image/svg+xml", "png": "image/png", "pdf": "application/pdf"}
# Every known key once, comma-separated, is under 200 characters; a longer ``keys`` is a 422.
MAX_KEYS_LENGTH = 1000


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
             "round": t["round"], "variant": visible_variant(t["variant"], b),
             "variant_code": t["variant_code"],
             "state": t["state"], "metrics": t["metrics"], "ratings": t["ratings"],
             "simulated": origin[t["id"]].startswith("simulated")} for t in lab.store.trials()
            if origin[t["id"]] != "withdrawn" and not (exclude_simulated and origin[t["id"]].startswith("simulated"))]


# Statistics and figures take a second or more of CPU: they run in worker threads, at most
# HEAVY_AT_ONCE at a time, and a request waiting for its turn holds no thread (it awaits the
# limiter), so a burst of figure requests cannot take the threads other endpoints need.
HEAVY_AT_ONCE = 2


def _heavy(request: Request) -> anyio.CapacityLimiter:
    limiter = getattr(request.app.state, "heavy_limiter", None)
    if limiter is None:
        limiter = request.app.state.heavy_limiter = anyio.CapacityLimiter(HEAVY_AT_ONCE)
    return limiter


PAPER_LABEL = "as in the paper (trials pooled)"
ANALYSIS_FORMATS = {"json": "application/json", "csv": "text/csv", "tex": "application/x-tex"}


class AnalysisCache:
    """The last analysis, keyed by a digest of the trials it was computed from. One lock:
    two page loads at once compute it once."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._key: str | None = None
        self._value: dict[str, Any] | None = None

    def get(self, trials: list[dict[str, Any]], pairs: tuple[tuple[str, str], ...] = ()) -> dict[str, Any]:
        from app.analysis.analyze import analyze
        from app.analysis.tidy import from_trials

        key = hashlib.sha256(json.dumps([trials, pairs], sort_keys=True, default=str).encode()).hexdigest()
        with self._lock:
            if key != self._key or self._value is None:
                self._value = analyze(from_trials(trials), pairs=pairs).as_dict()
                self._key = key
            return self._value


def parse_pairs(text: str) -> tuple[tuple[str, str], ...]:
    """``"SFM:PTSFM,A:C"`` → pairs; HTTP 422 naming ``pairs`` when malformed."""
    out = []
    for item in (x.strip() for x in text.split(",") if x.strip()):
        a, sep, b = item.partition(":")
        if not sep or not a.strip() or not b.strip():
            raise HTTPException(422, f"pairs: expected A:B[,C:D...], got {item!r}")
        out.append((a.strip().upper(), b.strip().upper()))
    return tuple(out)


def analysis_of(request: Request, trials: list[dict[str, Any]], pairs: str = "") -> dict[str, Any]:
    from app.analysis.tidy import paper_design

    state = request.app.state
    if getattr(state, "analysis_cache", None) is None:
        state.analysis_cache = AnalysisCache()
    try:
        # The repeated-measures model is the paper's 2×2: a study's own navigator is left out
        # of it (its trials stay in the per-variant summaries).
        return state.analysis_cache.get(paper_design(trials), parse_pairs(pairs))
    except ValueError as exc:  # a pair naming a variant not in the study
        raise HTTPException(422, str(exc)) from None


PAIRS_QUERY = Query("", max_length=200, description="extra comparisons, e.g. SFM:PTSFM (letters when blinded)")


@router.get("/results")
async def results(request: Request, pairs: str = PAIRS_QUERY, exclude_simulated: bool | None = EXCLUDE_SIMULATED,
                  lab: Lab = Depends(get_lab)) -> dict:
    """The repeated-measures analysis (``analysis``: per-participant tests, factorial
    model, bootstrap CIs, order effects, MDE; see app.analysis.analyze) and, as before,
    per-variant summaries, Table II (Mann–Whitney U, rank-biserial r; labelled
    ``table2.label`` = "as in the paper (trials pooled)"), Cronbach's α, item
    correlations; JSON-safe. ``provenance``: how many trials had simulated participants, how
    many real people with a simulated robot, how many were real or withdrawn, and whether the
    simulated ones are left out (``exclude_simulated``)."""
    from app.analysis.paper_stats import compute_results

    def work() -> dict:
        exclude = excluding(lab, exclude_simulated)
        trials = stats_trials(lab, exclude)
        out = compute_results(trials)
        out["table2"]["label"] = PAPER_LABEL
        out["analysis"] = analysis_of(request, trials, pairs)
        origin = list(provenance(lab).values())
        out["provenance"] = {k: origin.count(k) for k in ("simulated_people", "simulated_robot", "real",
                                                            "withdrawn")} | {
            "exclude_simulated": exclude, "default_exclude": excluding(lab, None)}
        return out

    return await anyio.to_thread.run_sync(work, limiter=_heavy(request))


@router.get("/results/figure/{kind}.{fmt}", response_class=Response, responses={
    **NOT_FOUND, 200: {"content": {m: {} for m in MEDIA.values()}, "description": "the figure"}})
async def analysis_figure(kind: str, fmt: str, request: Request, exclude_simulated: bool | None = EXCLUDE_SIMULATED,
                          lab: Lab = Depends(get_lab)) -> Response:
    """participants | interaction | likert, from the repeated-measures analysis."""
    from app.analysis.figures import FORMATS
    from app.analysis.repeated_figures import KINDS, render

    if fmt not in FORMATS or kind not in KINDS:
        raise HTTPException(404, f"no figure {kind!r}.{fmt!r} (kinds: {', '.join(KINDS)}; "
                                 f"formats: {', '.join(FORMATS)})")
    exclude = excluding(lab, exclude_simulated)
    data = await anyio.to_thread.run_sync(lambda: render(kind, analysis_of(request, stats_trials(lab, exclude)), fmt),
                                          limiter=_heavy(request))
    return Response(data, media_type=MEDIA[fmt],
                    headers={"Content-Disposition": f'inline; filename="pedsafe-{kind}.{fmt}"'})


@router.get("/export/analysis.{fmt}", response_class=Response, responses={
    **NOT_FOUND, 200: {"content": {m: {} for m in ANALYSIS_FORMATS.values()}, "description": "the analysis"}})
async def export_analysis(fmt: str, request: Request, pairs: str = PAIRS_QUERY,
                          exclude_simulated: bool | None = EXCLUDE_SIMULATED,
                          lab: Lab = Depends(get_lab)) -> Response:
    """The repeated-measures analysis as JSON, a long CSV or LaTeX tables, of the trials the
    results page analyses (simulated ones left out of a real study unless asked)."""
    from app.analysis import report

    if fmt not in ANALYSIS_FORMATS:
        raise HTTPException(404, f"no analysis format {fmt!r} (one of {', '.join(ANALYSIS_FORMATS)})")

    def work() -> tuple[str, bool]:
        a = analysis_of(request, stats_trials(lab, excluding(lab, exclude_simulated)), pairs)
        body = {"json": lambda: json.dumps(a, indent=1, allow_nan=False), "csv": lambda: report.to_csv(a),
                "tex": lambda: report.to_tex(a)}[fmt]()
        return body, a["simulated"]

    body, simulated = await anyio.to_thread.run_sync(work, limiter=_heavy(request))
    sim = "-simulated" if simulated else ""
    return Response(body, media_type=ANALYSIS_FORMATS[fmt],
                    headers={"Content-Disposition": f'attachment; filename="pedsafe-analysis{sim}.{fmt}"'})


@router.get("/results/figure.{fmt}", response_class=Response, responses={
    **NOT_FOUND, 200: {"content": {m: {} for m in MEDIA.values()}, "description": "the figure"}})
async def figure(request: Request, fmt: str,
                 keys: str = Query("metrics", max_length=MAX_KEYS_LENGTH,
                                   description="metrics | ratings | all | k1,k2,... (each key once)"),
                 exclude_simulated: bool | None = EXCLUDE_SIMULATED, lab: Lab = Depends(get_lab)) -> Response:
    from app.analysis.figures import FORMATS, results_figure

    if fmt not in FORMATS:
        raise HTTPException(404, f"no figure format {fmt!r} (one of {', '.join(FORMATS)})")
    sel: str | list[str] = keys if keys in ("metrics", "ratings", "all") else \
        [k.strip() for k in keys.split(",") if k.strip()]
    try:
        exclude = excluding(lab, exclude_simulated)
        data = await anyio.to_thread.run_sync(lambda: results_figure(stats_trials(lab, exclude), sel, fmt=fmt),
                                              limiter=_heavy(request))
    except ValueError as exc:
        raise HTTPException(422, f"keys: {exc}") from None
    # The file name from the request's own words only when it is a group name (no header injection).
    name = keys if keys in ("metrics", "ratings", "all") else "selection"
    return Response(data, media_type=MEDIA[fmt],
                    headers={"Content-Disposition": f'inline; filename="pedsafe-{name}.{fmt}"'})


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


@router.get("/export/trials.csv", response_class=Response,
            responses={200: {"content": {"text/csv": {}}, "description": "one row per trial"}})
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
                    t["variant_code"], visible_variant(t["variant"], b) or "", t["state"], csv_cell(t["reason"]),
                    csv_cell(t["end_reason"]), csv_cell(t["requeued_from"]), csv_cell(t["replaced_by"]),
                    iso_time(t["started_at"]), iso_time(t["ended_at"]),
                    int(bool(t["simulated"] or p["simulated"] or sim_study)),
                    *[csv_cell(m.get(k)) for k in METRIC_COLUMNS], *[csv_cell(r.get(k)) for k in RATING_COLUMNS]])
    name = "pedsafe-trials-simulated.csv" if sim_study else "pedsafe-trials.csv"
    return Response(buf.getvalue(), media_type="text/csv",
                    headers={"Content-Disposition": f'attachment; filename="{name}"'})
