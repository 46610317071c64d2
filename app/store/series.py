"""Each trial's 50 Hz time series: a tick sink that records it and its .npz file.

The recorder keeps references to the ticks of the running trial (cheap on the
control thread); the arrays are built by ``take`` on the caller's thread once
the trial has ended. Files are written to a temporary name, fsynced and renamed,
so a series file either exists whole or not at all.

Arrays in a series file (T ticks, N pedestrians padded with NaN, K walls):
``t`` (T,) trial time [s]; ``robot_xy`` (T, 2) [m]; ``robot_theta`` (T,) [rad];
``robot_v`` (T,) [m/s]; ``robot_omega`` (T,) [rad/s]; ``v_cmd``, ``omega_cmd``
(T,) command sent; ``ped_xy``, ``ped_vel`` (T, N, 2) the pedestrians the metrics
use (simulator ground truth when the link has it, else the tracked ones);
``tracked_xy`` (T, M, 2) what perception reported; ``force``, ``f_des`` (T, 2) [N];
``s`` (T,) social stress S [N]; ``pttc_min`` (T,) [s] (inf: none approaching);
``compute_s``, ``period_s`` (T,) tick timing [s]; ``walls`` (K, 2, 2) at trial
start; ``goal``, ``start`` (2,); ``meta`` a JSON string (trial id, variant,
params, participant code, simulated flag).
"""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path
from typing import Any

import numpy as np

from app.control.ticks import TickRecord, TrialInfo


def _pad(rows: list[np.ndarray], width: int | None = None) -> np.ndarray:
    n = max([r.shape[0] for r in rows] + [width or 0])
    out = np.full((len(rows), max(n, 1), 2), np.nan)
    for i, r in enumerate(rows):
        if r.shape[0]:
            out[i, : r.shape[0]] = r
    return out


class SeriesRecorder:
    """Tick sink collecting the running trial's ticks; ``take(trial_id)`` hands them over."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._current: int | None = None
        self._ticks: list[TickRecord] = []
        self._done: dict[int, tuple[TrialInfo, list[TickRecord]]] = {}
        self._info: TrialInfo | None = None

    def on_trial_start(self, info: TrialInfo) -> None:
        with self._lock:
            self._current, self._info, self._ticks = info.trial_id, info, []

    def on_tick(self, record: TickRecord) -> None:
        if record.trial_id is not None and record.trial_id == self._current:
            self._ticks.append(record)

    def on_trial_end(self, info: TrialInfo, state: str, reason: str | None) -> None:
        with self._lock:
            if self._current == info.trial_id:
                self._done[info.trial_id] = (self._info or info, self._ticks)
                self._current, self._ticks = None, []

    def take(self, trial_id: int) -> dict[str, Any] | None:
        """The finished trial's arrays (see module doc), or None if nothing was recorded."""
        with self._lock:
            item = self._done.pop(trial_id, None)
        if item is None or not item[1]:
            return None
        info, ticks = item
        return build_arrays(info, ticks)


def build_arrays(info: TrialInfo, ticks: list[TickRecord]) -> dict[str, Any]:
    # A link that steps on its own thread (SimLink) may be observed twice at one instant:
    # keep one sample per instant, so ``t`` is strictly increasing.
    kept: list[TickRecord] = []
    for r in ticks:
        if not kept or r.obs.t > kept[-1].obs.t:
            kept.append(r)
    ticks = kept
    obs = [r.obs for r in ticks]
    truth = all(o.truth_ped_pos is not None for o in obs)
    ped_xy = [np.asarray(o.truth_ped_pos if truth else o.ped_pos, float).reshape(-1, 2) for o in obs]
    ped_vel = [np.asarray(o.truth_ped_vel if truth and o.truth_ped_vel is not None else o.ped_vel,
                          float).reshape(-1, 2) for o in obs]
    width = max(p.shape[0] for p in ped_xy)

    def nav(attr: str, shape: tuple[int, ...]) -> np.ndarray:
        return np.array([np.asarray(getattr(r.nav, attr), float) if r.nav is not None
                         else np.full(shape, np.nan) for r in ticks]).reshape((len(ticks),) + shape)

    pttc_min = np.array([float(np.min(r.nav.pttc)) if r.nav is not None and np.size(r.nav.pttc)
                         else np.inf for r in ticks])
    return {
        "t": np.array([r.t for r in ticks], float),
        "robot_xy": np.array([[o.robot.x, o.robot.y] for o in obs], float),
        "robot_theta": np.array([o.robot.theta for o in obs], float),
        "robot_v": np.array([o.robot.v for o in obs], float),
        "robot_omega": np.array([o.robot.omega for o in obs], float),
        "v_cmd": np.array([r.v_cmd for r in ticks], float),
        "omega_cmd": np.array([r.omega_cmd for r in ticks], float),
        "ped_xy": _pad(ped_xy, width),
        "ped_vel": _pad(ped_vel, width),
        "tracked_xy": _pad([np.asarray(o.ped_pos, float).reshape(-1, 2) for o in obs]),
        "force": nav("force", (2,)),
        "f_des": nav("f_des", (2,)),
        "s": nav("s", ()),
        "pttc_min": pttc_min,
        "compute_s": np.array([r.compute_s for r in ticks], float),
        "period_s": np.array([r.period_s for r in ticks], float),
        "walls": np.asarray(obs[0].walls, float).reshape(-1, 2, 2),
        "goal": np.asarray(obs[0].goal, float).reshape(2),
        "start": np.array([obs[0].robot.x, obs[0].robot.y], float),
        "meta": json.dumps({"trial_id": info.trial_id, "participant_code": info.participant_code,
                            "variant_code": info.variant_code, "variant": info.variant,
                            # While blinded the file must not tell the variant (T_h would).
                            "params": info.params if info.variant is not None else None,
                            "simulated": info.simulated,
                            "ground_truth_pedestrians": truth}, default=str),
    }


def save_series(path: str | os.PathLike, arrays: dict[str, Any]) -> Path:
    """Write ``arrays`` to ``path`` (.npz) durably: temp file, fsync, rename, fsync the directory."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    with open(tmp, "wb") as fh:
        np.savez(fh, **{k: np.asarray(v) for k, v in arrays.items()})  # type: ignore[arg-type]
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    dfd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)
    return path


def load_series(path: str | os.PathLike) -> dict[str, Any]:
    with np.load(path, allow_pickle=False) as z:
        out: dict[str, Any] = {k: z[k] for k in z.files}
    out["meta"] = json.loads(str(out["meta"]))
    return out
