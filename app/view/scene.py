"""What the live view and the recordings show, as plain arrays (no renderer here).

``Frame`` is one instant of a trial — robot pose, pedestrians, walls, the force
breakdown and the command — built from a ``TickRecord`` (live) or taken from a
``ReplaySeries`` (a finished trial). ``app.view.draw`` draws frames with viser;
``app.recording.writer`` writes them to rerun and ``app.recording.reader`` reads them back.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.control.ticks import TickRecord
from nav_core.navigators import PAPER_VARIANTS
from nav_core.params import Params, Variant
from nav_core.state import RobotState

# Display horizon for pedestrian predictions when the variant's own T_h is 0 (SFM,
# TSFM): Table I's T_h of the predictive variants, so every trial looks alike.
DEFAULT_PREDICTION_S = 2.0
# Sizes drawn by both the viser view and the recordings.
ROBOT_SIZE = (0.61, 0.58, 0.25)  # Agilex Scout Mini [m]
PED_RADIUS, PED_HEIGHT = 0.25, 1.7  # [m]


def prediction_horizon(params: Mapping[str, Any] | Params | None) -> float:
    """T_h [s] to draw pedestrian predictions over (the variant's, else 2 s)."""
    t_h = params.t_h if isinstance(params, Params) else (params or {}).get("t_h", 0.0)
    try:
        t_h = float(t_h)
    except (TypeError, ValueError):
        t_h = 0.0
    return t_h if math.isfinite(t_h) and t_h > 0 else DEFAULT_PREDICTION_S


def params_from_mapping(values: Mapping[str, Any] | None) -> Params | None:
    """``Params`` from a trial's parameter dict, or None if it is not a valid set."""
    if not values:
        return None
    try:
        return Params.from_mapping(dict(values))
    except (ValueError, TypeError):
        return None


@dataclass(frozen=True)
class Frame:
    """One instant. ``t`` trial time [s]; pose ``x``, ``y`` [m], ``theta`` [rad];
    ``v`` [m/s], ``omega`` [rad/s]; ``ped_pos``/``ped_vel`` (N, 2); ``ped_ids`` (N,);
    ``walls`` (K, 2, 2); ``goal`` (2,) or None. Forces [N] — ``f_des`` (2,), ``f_soc``
    (N, 2), ``f_bnd`` (K, 2), ``force`` (2,) — and ``pttc`` (N,) [s], ``s`` [N] are
    None when the navigator did not run. ``v_cmd`` [m/s], ``omega_cmd`` [rad/s]."""

    t: float
    x: float
    y: float
    theta: float
    v: float
    omega: float
    ped_pos: np.ndarray
    ped_vel: np.ndarray
    ped_ids: np.ndarray
    walls: np.ndarray
    goal: np.ndarray | None
    f_des: np.ndarray | None
    f_soc: np.ndarray | None
    f_bnd: np.ndarray | None
    force: np.ndarray | None
    pttc: np.ndarray | None
    s: float
    v_cmd: float
    omega_cmd: float
    mode: str = "trial"

    @property
    def robot(self) -> RobotState:
        return RobotState(self.x, self.y, self.theta, self.v, self.omega)

    def scalar(self, name: str) -> float:
        """The recorded scalar ``name`` (see ``app.recording.writer.SCALARS``); NaN if undefined."""
        if name == "pttc":
            if self.pttc is None:
                return math.nan
            finite = self.pttc[np.isfinite(self.pttc) & (self.pttc > 0)]
            return float(finite.min()) if finite.size else math.nan
        if name == "distance":
            if not len(self.ped_pos):
                return math.nan
            return float(np.min(np.hypot(self.ped_pos[:, 0] - self.x, self.ped_pos[:, 1] - self.y)))
        if name == "speed":
            return float(self.v)
        if name == "force":
            return math.nan if self.force is None else float(np.hypot(*self.force))
        if name == "s":
            return float(self.s)
        return float(getattr(self, name))


def _arr(a, shape_tail: tuple[int, ...]) -> np.ndarray:
    out = np.asarray(a, dtype=float)
    return out.reshape((-1,) + shape_tail) if out.size else np.zeros((0,) + shape_tail)


def frame_from_tick(rec: TickRecord) -> Frame:
    """Copy what the view/recorder need out of a control tick."""
    obs, nav = rec.obs, rec.nav
    ped_pos = _arr(obs.ped_pos, (2,))
    ids = np.asarray(obs.ped_ids).reshape(-1)
    if ids.shape[0] != ped_pos.shape[0]:
        ids = np.arange(ped_pos.shape[0])
    goal = None if obs.goal is None else np.asarray(obs.goal, dtype=float).reshape(2)
    return Frame(
        t=float(rec.t), x=float(obs.robot.x), y=float(obs.robot.y), theta=float(obs.robot.theta),
        v=float(obs.robot.v), omega=float(obs.robot.omega),
        ped_pos=ped_pos, ped_vel=_arr(obs.ped_vel, (2,)), ped_ids=ids,
        walls=_arr(obs.walls, (2, 2)), goal=goal,
        f_des=None if nav is None else np.asarray(nav.f_des, dtype=float).reshape(2),
        f_soc=None if nav is None else _arr(nav.f_soc, (2,)),
        f_bnd=None if nav is None else _arr(nav.f_bnd, (2,)),
        force=None if nav is None else np.asarray(nav.force, dtype=float).reshape(2),
        pttc=None if nav is None else np.asarray(nav.pttc, dtype=float).reshape(-1),
        s=math.nan if nav is None else float(nav.s),
        v_cmd=float(rec.v_cmd), omega_cmd=float(rec.omega_cmd), mode=rec.mode)


@dataclass(frozen=True)
class ReplaySeries:
    """A finished trial's time series, for the replay scrubber.

    ``frames`` in time order; ``variant``/``params`` the navigator in force (``variant``
    None while the study is blinded: the view then draws no field); ``info`` free
    metadata (participant code, variant code, outcome ...).
    """

    trial_id: int
    frames: tuple[Frame, ...]
    variant: Variant | None = None
    params: Params | None = None
    info: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        if not self.frames:
            raise ValueError("frames: a replay needs at least one frame")

    @functools.cached_property
    def times(self) -> np.ndarray:
        return np.array([f.t for f in self.frames])

    @functools.cached_property
    def xy(self) -> np.ndarray:
        """(T, 2) robot positions [m]."""
        return np.array([[f.x, f.y] for f in self.frames])

    def path_until(self, t: float) -> np.ndarray:
        """(M, 2) robot path from the start to trial time ``t`` [s]."""
        i = int(np.searchsorted(self.times, t + 1e-6, side="right"))
        return self.xy[:max(i, 1)]

    @property
    def duration(self) -> float:
        return self.frames[-1].t - self.frames[0].t

    def at(self, t: float) -> Frame:
        """The last frame at or before trial time ``t`` [s] (the first if earlier).

        Times within 1 µs count as equal: sums of 0.02 s steps are not exact."""
        i = int(np.searchsorted(self.times, t + 1e-6, side="right")) - 1
        return self.frames[max(i, 0)]


def _paper_variant(variant) -> Variant | None:
    """The paper's variant, or None (unknown while blinded, or a study's own navigator,
    which has no force field to redraw)."""
    return Variant(variant) if variant in PAPER_VARIANTS else None


def series_from_ticks(trial_id: int, ticks: Sequence[TickRecord], *,
                      variant: Variant | str | None = None, params: Params | None = None,
                      info: Mapping[str, Any] | None = None) -> ReplaySeries:
    """A replay from the ticks of one trial (e.g. those the view kept in memory)."""
    frames = tuple(frame_from_tick(r) for r in ticks)
    return ReplaySeries(trial_id=int(trial_id), frames=frames,
                        variant=_paper_variant(variant),
                        params=params, info=info)


def series_from_arrays(arrays: Mapping[str, Any]) -> ReplaySeries:
    """A replay from a trial's saved time series (``app.store.series`` .npz arrays).

    That format keeps the total and desired forces but not each social/boundary
    force, so the replay draws those two (the field is recomputed from the state);
    pedestrians padded with NaN are dropped per frame. Walls and goal are the ones
    at trial start. ``variant``/``params`` come from ``meta`` (absent while blinded).
    """
    meta = arrays.get("meta") or {}
    if isinstance(meta, str):
        import json

        meta = json.loads(meta)
    t = np.asarray(arrays["t"], dtype=float)
    xy = np.asarray(arrays["robot_xy"], dtype=float)
    theta, v = np.asarray(arrays["robot_theta"], float), np.asarray(arrays["robot_v"], float)
    omega = np.asarray(arrays.get("robot_omega", np.zeros_like(t)), float)
    ped_xy = np.asarray(arrays["ped_xy"], float).reshape(len(t), -1, 2)
    ped_vel = np.asarray(arrays["ped_vel"], float).reshape(len(t), -1, 2)
    force = np.asarray(arrays["force"], float).reshape(len(t), 2)
    f_des = np.asarray(arrays["f_des"], float).reshape(len(t), 2)
    s = np.asarray(arrays.get("s", np.full(len(t), np.nan)), float).reshape(len(t))
    v_cmd = np.asarray(arrays.get("v_cmd", np.zeros_like(t)), float)
    w_cmd = np.asarray(arrays.get("omega_cmd", np.zeros_like(t)), float)
    walls = np.asarray(arrays.get("walls", np.zeros((0, 2, 2))), float).reshape(-1, 2, 2)
    goal = arrays.get("goal")
    goal = None if goal is None else np.asarray(goal, float).reshape(2)
    frames = []
    for i in range(len(t)):
        present = np.isfinite(ped_xy[i]).all(axis=1)
        has_nav = bool(np.isfinite(force[i]).all())
        frames.append(Frame(
            t=float(t[i]), x=float(xy[i, 0]), y=float(xy[i, 1]), theta=float(theta[i]),
            v=float(v[i]), omega=float(omega[i]), ped_pos=ped_xy[i][present],
            ped_vel=np.nan_to_num(ped_vel[i][present]), ped_ids=np.flatnonzero(present),
            walls=walls, goal=goal, f_des=f_des[i] if has_nav else None, f_soc=None, f_bnd=None,
            force=force[i] if has_nav else None, pttc=None, s=float(s[i]),
            v_cmd=float(v_cmd[i]), omega_cmd=float(w_cmd[i])))
    variant = meta.get("variant")
    return ReplaySeries(trial_id=int(meta.get("trial_id", 0)), frames=tuple(frames),
                        variant=_paper_variant(variant),
                        params=params_from_mapping(meta.get("params")), info=meta)

