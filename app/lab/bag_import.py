"""Trials scored from a recording entering a study (``pedsafe import-bag``).

A lab that ran passing trials before pedsafe (or on another robot) analyses them beside
its new ones: each scored trial of a bag takes the place of the participant's next
scheduled trial (of ``variant`` when given, else whatever the schedule has next, for a
recording made in the schedule's order), with its series file written as the console
writes a live trial's, its metrics, the participant's ratings if given, and an ``import``
event naming the bag and its SHA-256 in the audit log. All trials of an import land in one
transaction, or none.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from app.store.repository import Store
from app.store.rows import TrialRow
from app.store.series import save_series
from app.study.protocol import ProtocolError, TrialState
from nav_core.forces import pttc
from robot_link.bags.score import BagScore, ScoredTrial
from robot_link.bags.split import select

RATING_ITEMS = ("comfort", "smoothness", "distance", "speed")


def series_of(score: BagScore, trial: ScoredTrial) -> dict[str, Any]:
    """The trial's window as a series (app.store.series' arrays); the navigator's forces
    were not recorded, so they are NaN."""
    s = score.replayed
    assert s is not None, "scored for import: the replayed samples are kept"
    idx = select(s.t, trial.window)
    t = s.t[idx] - s.t[idx[0]]
    robot, xy, vel = s.robot[idx], s.ped_xy[idx], s.ped_vel[idx]
    heading = np.c_[np.cos(robot[:, 2]), np.sin(robot[:, 2])] * robot[:, 3:4]
    d = robot[:, None, :2] - xy
    tc = np.array([pttc(d[i][np.isfinite(d[i]).all(axis=1)],
                        (vel[i] - heading[i])[np.isfinite(d[i]).all(axis=1)]).min(initial=math.inf)
                   for i in range(t.size)])
    nan2 = np.full((t.size, 2), np.nan)
    return {"t": t, "robot_xy": robot[:, :2], "robot_theta": robot[:, 2], "robot_v": robot[:, 3],
            "robot_omega": robot[:, 4], "v_cmd": s.cmd[idx, 0], "omega_cmd": s.cmd[idx, 1],
            "ped_xy": xy, "ped_vel": vel, "tracked_xy": xy, "force": nan2, "f_des": nan2,
            "s": np.full(t.size, np.nan), "pttc_min": tc, "compute_s": np.full(t.size, np.nan),
            "period_s": np.r_[np.nan, np.diff(t)], "walls": s.walls[idx[0]].reshape(-1, 2, 2),
            "goal": robot[-1, :2], "start": robot[0, :2],
            "meta": json.dumps({"imported": True, "bag": Path(score.path).name, "sha256": score.sha256,
                                "window": [trial.window.start, trial.window.end], "variant": None,
                                "params": None, "simulated": False, "ground_truth_pedestrians": False})}


def import_scores(store: Store, scores: list[BagScore], participant_code: str, variant: str | None,
                  ratings: list[dict[str, int]] | None) -> list[TrialRow]:
    """Fill the participant's scheduled trials with the scored trials (those with an
    encounter); ValueError/ProtocolError naming what is wrong, with nothing written."""
    people = [p for p in store.participants() if p.code.casefold() == participant_code.casefold()]
    if not people:
        raise ValueError(f"--participant: no participant {participant_code!r} in this study "
                         "(register them in the console first: their consent is recorded there)")
    pid = people[0].id
    scored = [(s, t) for s in scores for t in s.trials if t.metrics is not None]
    if not scored:
        raise ValueError("no trial with an encounter in the bag(s): nothing to import")
    if ratings is not None and len(ratings) != len(scored):
        raise ValueError(f"--ratings: {len(ratings)} rows for {len(scored)} scored trials")
    slots = [t for t in store.trials(pid, states=(TrialState.SCHEDULED,))
             if variant is None or t.variant == variant]
    if len(slots) < len(scored):
        what = f"scheduled {variant} trials" if variant else "scheduled trials"
        raise ProtocolError(f"participant {participant_code!r} has {len(slots)} {what} left, "
                            f"{len(scored)} needed")
    items = []
    for i, ((score, trial), slot) in enumerate(zip(scored, slots)):
        path = save_series(store.series_dir / f"{store.file_stem(slot.id)}.npz", series_of(score, trial))
        start = score.start_ns * 1e-9
        items.append({"id": slot.id, "metrics": trial.metrics, "series_path": str(path.relative_to(store.data_dir)),
                      "started_at": start + trial.window.start, "ended_at": start + trial.window.end,
                      "ratings": None if ratings is None else ratings[i],
                      "detail": {"imported": True, "bag": Path(score.path).name, "sha256": score.sha256,
                                 "window": [trial.window.start, trial.window.end], "how": trial.window.how}})
    return store.import_trials(items)


def read_ratings(path: Path) -> list[dict[str, int]]:
    """A CSV with the columns comfort, smoothness, distance, speed (1-5), one row per trial
    in the order of the bag(s); ValueError naming the row and column."""
    import csv

    if not path.is_file():
        raise ValueError(f"--ratings: {path} is not a readable file")
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in RATING_ITEMS if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"--ratings: {path} has no column {', '.join(missing)}")
        rows = []
        for n, row in enumerate(reader, start=2):
            out = {}
            for c in RATING_ITEMS:
                try:
                    v = int(row[c])
                except (TypeError, ValueError):
                    v = 0
                if not 1 <= v <= 5:
                    raise ValueError(f"--ratings: {path} row {n} column {c}: expected 1-5, got {row[c]!r}")
                out[c] = v
            rows.append(out)
    return rows
