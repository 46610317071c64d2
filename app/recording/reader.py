"""Reading a rerun recording written by ``app.recording.writer.TrialRecorder`` back, without a viewer.

``read_columns`` gives every temporal entity of a ``.rrd`` file as plain column lists
merged in time order; ``read_recording`` rebuilds the trial as an
``app.view.scene.ReplaySeries`` (robot poses, pedestrians, force breakdown, scalars,
walls and goal as they were at each tick) for the 3D view's replay and the tests.
The entity layout it expects is the one documented in ``app.recording.writer``.
"""

from __future__ import annotations

import bisect
import math
from pathlib import Path

import numpy as np
import pyarrow as pa

from app.recording.writer import FORCE_KINDS, SCALARS, TIMELINE
from app.view.scene import Frame, ReplaySeries, params_from_mapping
from nav_core.navigators import PAPER_VARIANTS
from nav_core.params import Variant


def read_columns(path: str | Path) -> dict[str, dict[str, list]]:
    """Every temporal entity of ``path`` as {entity: {component: rows, "t": times [s]}}.

    Rows of several chunks are merged in time order. Static rows and recording
    properties go under the entity with ``t`` empty.
    """
    from rerun.chunk import RrdReader

    merged: dict[str, dict[str, list]] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if n not in ("rerun.controls.RowId", TIMELINE)]
        cols = {n: batch.column(n).to_pylist() for n in names}
        times = None
        if TIMELINE in batch.schema.names:  # duration[ns] → seconds, without timedelta
            times = (batch.column(TIMELINE).cast(pa.int64()).to_numpy() * 1e-9).tolist()
        entry = merged.setdefault(chunk.entity_path, {"t": []})
        n_rows = chunk.num_rows
        entry["t"].extend([] if times is None else times)
        for name, rows in cols.items():
            entry.setdefault(name, []).extend(rows)
        entry.setdefault("_rows", []).append(n_rows)
    for entry in merged.values():
        if entry["t"]:
            order = np.argsort(entry["t"], kind="stable")
            for key, rows in entry.items():
                if key != "_rows" and len(rows) == len(order):
                    entry[key] = [rows[i] for i in order]
    return merged


def read_recording(path: str | Path) -> ReplaySeries:
    """A recording written by ``TrialRecorder`` as a ``ReplaySeries`` (no viewer needed)."""
    cols = read_columns(path)
    props = {k.rsplit("/", 1)[-1]: {n: v[0][0] for n, v in e.items()
                                    if n not in ("t", "_rows") and v and v[0]}
             for k, e in cols.items() if k.startswith("/__properties/")}
    trial = props.get("trial", {})
    variant = trial.get("variant") or props.get("outcome", {}).get("variant")
    params = params_from_mapping(props.get("params"))

    robot = cols.get("/world/robot")
    if robot is None or not robot["t"]:
        raise ValueError(f"{path}: no robot poses recorded")
    t = np.array(robot["t"])
    xy = np.array([r[0][:2] for r in robot["Transform3D:translation"]])
    q = np.array([r[0] for r in robot["Transform3D:quaternion"]])
    theta = 2 * np.arctan2(q[:, 2], q[:, 3])
    scal = {n: _by_time(cols.get(f"/scalars/{n}"), t, "Scalars:scalars", scalar=True)
            for n in SCALARS}
    peds = _by_time(cols.get("/world/peds"), t, "Points3D:positions")
    ids = _by_time(cols.get("/world/peds"), t, "ped_id")
    vel = _by_time(cols.get("/world/peds/velocity"), t, "Arrows3D:vectors")
    forces = {k: _forces_by_time(cols.get(f"/world/forces/{k}"), t) for k in FORCE_KINDS}
    walls_e = cols.get("/world/walls", {"t": []})
    goal_e = cols.get("/world/goal", {"t": []})

    frames = []
    for i, ti in enumerate(t):
        pos = np.array(peds[i] or np.zeros((0, 3)), dtype=float).reshape(-1, 3)[:, :2]
        pv = np.array(vel[i] or np.zeros((0, 3)), dtype=float).reshape(-1, 3)[:, :2]
        walls = _last_at(walls_e, ti, "LineStrips3D:strips")
        goal = _last_at(goal_e, ti, "Points3D:positions")
        f = {k: forces[k][i] for k in FORCE_KINDS}
        has_nav = f["total"] is not None
        frames.append(Frame(
            t=float(ti), x=float(xy[i, 0]), y=float(xy[i, 1]), theta=float(theta[i]),
            v=scal["speed"][i], omega=scal["omega"][i],
            ped_pos=pos, ped_vel=pv,
            ped_ids=np.array(ids[i] if ids[i] is not None else np.arange(len(pos)), dtype=int),
            walls=np.zeros((0, 2, 2)) if walls is None
            else np.array(walls, dtype=float)[:, :, :2].reshape(-1, 2, 2),
            goal=None if goal is None else np.array(goal[0][:2], dtype=float),
            f_des=f["desired"].reshape(2) if has_nav else None,
            f_soc=f["social"] if has_nav else None,
            f_bnd=f["boundary"] if has_nav else None,
            force=f["total"].reshape(2) if has_nav else None,
            pttc=None, s=scal["s"][i], v_cmd=scal["v_cmd"][i], omega_cmd=scal["omega_cmd"][i]))
    return ReplaySeries(trial_id=int(trial.get("trial_id", 0)), frames=tuple(frames),
                        variant=None if variant not in PAPER_VARIANTS else Variant(variant), params=params,
                        info={**trial, **{f"outcome_{k}": v for k, v in props.get("outcome", {}).items()}})


def _rows_by_t(entry, key):
    if entry is None or key not in entry:
        return {}
    return {round(ti, 9): row for ti, row in zip(entry["t"], entry[key])}


def _by_time(entry, t, key, scalar=False):
    rows = _rows_by_t(entry, key)
    out = [rows.get(round(ti, 9)) for ti in t]
    if scalar:
        return [math.nan if r is None or not r else float(r[0]) for r in out]
    return out


def _forces_by_time(entry, t):
    fx, fy = _rows_by_t(entry, "fx"), _rows_by_t(entry, "fy")
    out = []
    for ti in t:
        key = round(ti, 9)
        out.append(None if key not in fx else np.column_stack([fx[key], fy[key]]).reshape(-1, 2))
    return out


def _last_at(entry, t, key):
    """The row of ``key`` logged last at or before ``t`` (entries are time-sorted)."""
    times = entry.get("t", [])
    i = bisect.bisect_right(times, t + 1e-12) - 1
    return entry[key][i] if i >= 0 and key in entry else None
