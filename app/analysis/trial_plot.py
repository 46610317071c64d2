"""Publication figure of one simulated trial: the encounter from above, speed and PTTC below.

Why it lives here and not in nav_core: nav_core is pure numpy without I/O (it runs in the
robot's control loop, which must not import matplotlib); a figure is a file written for a
reader. ``trial_figure(result)`` takes a ``nav_core.sim.TrialResult`` and returns a
matplotlib Figure that ``savefig`` writes as vector PDF/SVG (or PNG).

Top: an equal-aspect top view of the encounter (walls, both paths, dots every
``tick_every`` seconds with a time label every fifth, the two bodies drawn to scale at the
closest approach), with the passing point (robot and pedestrian 0 level along the
start→goal axis; D_lat), D_min (the closest centre-to-centre approach, interpolated
between samples as nav_core.metrics does) and where T_p (the least PTTC, eq. 5) occurred.
Below, on one time axis: the robot's speed and the PTTC of each pedestrian, with the same
three moments as vertical lines.
"""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

from app.common.palette import FORCE_HEX  # noqa: E402
from nav_core.forces import pttc  # noqa: E402
from nav_core.navigators import variant_label  # noqa: E402
from nav_core.params import Variant  # noqa: E402
from nav_core.pedestrian import DEFAULT_MODEL  # noqa: E402
from nav_core.sim import TrialResult  # noqa: E402

# TrialResult's force field -> its colour (app.common.palette: the view's and the console's).
FORCE_COLOURS = {"f_des": FORCE_HEX["desired"], "f_soc": FORCE_HEX["social"],
                 "f_bnd": FORCE_HEX["boundary"], "force": FORCE_HEX["total"]}
ROBOT, PED = "#212121", "#e65100"
MOMENTS = {"pass": "#1565c0", "dmin": "#2e7d32", "tp": "#c62828"}
_PTTC_TOP = 10.0  # [s] the PTTC axis shows 0..10 s: beyond, no navigator reacts (T_cr = 2.5 s)


def closest_approach(result: TrialResult) -> tuple[float, int, np.ndarray, np.ndarray]:
    """(t [s], pedestrian j, robot (2,) [m], pedestrian (2,) [m]) at the least centre distance,
    the relative position taken linear between samples (as nav_core.metrics' D_min)."""
    rel = result.ped_pos - result.robot_xy[:, None, :]  # (T, N, 2)
    r0, r1 = rel[:-1], rel[1:]
    dr = r1 - r0
    dd = (dr * dr).sum(-1)
    lam = np.clip(-(r0 * dr).sum(-1) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)  # (T-1, N)
    dist = np.linalg.norm(r0 + lam[..., None] * dr, axis=-1)
    k, j = np.unravel_index(np.nanargmin(dist), dist.shape)
    a = lam[k, j]
    robot = (1 - a) * result.robot_xy[k] + a * result.robot_xy[k + 1]
    ped = (1 - a) * result.ped_pos[k, j] + a * result.ped_pos[k + 1, j]
    return float(result.t[k] + a * result.dt), int(j), robot, ped


def least_pttc(result: TrialResult) -> tuple[float, int, int] | None:
    """(T_p [s], sample k, pedestrian j) of the least positive PTTC over the trial, from the
    recorded states (eq. 5 with v_rel = u_ped − v e_θ); None if no pair ever approached."""
    heading = np.stack((np.cos(result.robot_theta), np.sin(result.robot_theta)), axis=-1)
    d = result.robot_xy[:, None, :] - result.ped_pos
    tc = pttc(d, result.ped_vel - (result.robot_v[:, None] * heading)[:, None, :])  # (T, N)
    if not np.isfinite(tc).any():
        return None
    k, j = np.unravel_index(np.argmin(tc), tc.shape)
    return float(tc[k, j]), int(k), int(j)


def _ticks(ax, t, xy, colour, every: float, label_every: int) -> None:
    """Dots on a path every ``every`` seconds; a time label on every ``label_every``-th."""
    for n, when in enumerate(np.arange(0.0, t[-1] + 1e-9, every)):
        k = int(np.searchsorted(t, when - 1e-9))
        if k >= len(t) or not np.isfinite(xy[k]).all():
            continue
        ax.plot(*xy[k], "o", ms=2.2, color=colour, zorder=4)
        if n % label_every == 0 and n:
            ax.annotate(f"{when:g} s", xy[k], xytext=(0, 4 if colour == ROBOT else -4), textcoords="offset points",
                        ha="center", va="bottom" if colour == ROBOT else "top", fontsize=6, color=colour)


def trial_figure(result: TrialResult, *, tick_every: float = 1.0, window: float | None = 8.0,
                 width_in: float = 7.0) -> Figure:
    """The publication figure (module docstring). ``tick_every`` [s] between time dots;
    ``window`` [m] the half-width of the top view around the closest approach along x
    (None: the whole trial); ``width_in`` the figure width [in] (7 in: a two-column page)."""
    if len(result) < 2:
        raise ValueError("result: a trial of at least two samples is needed for a figure")
    plt.rcParams.update({"font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "legend.fontsize": 7})
    t_cpa, j_cpa, robot_cpa, ped_cpa = closest_approach(result)
    metrics = result.metrics
    t_pass = float(metrics.t_pass) if metrics is not None else math.nan
    tp = least_pttc(result)

    walls = np.asarray(result.walls).reshape(-1, 2, 2)
    everything = np.concatenate([result.robot_xy, result.ped_pos.reshape(-1, 2)])
    everything = everything[np.isfinite(everything).all(axis=1)]
    x_lo, x_hi = everything[:, 0].min() - 0.5, everything[:, 0].max() + 0.5
    if window is not None:
        x_lo, x_hi = max(x_lo, robot_cpa[0] - window), min(x_hi, robot_cpa[0] + window)
    ys = walls[..., 1].ravel() if len(walls) else everything[:, 1]
    y_lo, y_hi = min(ys.min(), everything[:, 1].min()) - 0.3, max(ys.max(), everything[:, 1].max()) + 0.3
    top_h = width_in * 0.8 * (y_hi - y_lo) / (x_hi - x_lo)
    fig = plt.figure(figsize=(width_in, top_h + 3.4), layout="constrained")
    grid = fig.add_gridspec(3, 1, height_ratios=[top_h + 0.5, 1.45, 1.45])

    top = fig.add_subplot(grid[0])
    for seg in walls:
        top.plot(seg[:, 0], seg[:, 1], color="0.45", lw=2.5, solid_capstyle="butt")
    top.plot(*result.robot_xy.T, color=ROBOT, lw=1.2, label="robot")
    for j in range(result.ped_pos.shape[1]):
        top.plot(*result.ped_pos[:, j].T, color=PED, lw=1.0, label="pedestrian" if j == 0 else None)
        _ticks(top, result.t, result.ped_pos[:, j], PED, tick_every, 5)
    _ticks(top, result.t, result.robot_xy, ROBOT, tick_every, 5)
    # The bodies to scale at the closest approach, and D_min between their centres.
    top.add_patch(Circle((robot_cpa[0], robot_cpa[1]), DEFAULT_MODEL.robot_radius, fc="none", ec=ROBOT, lw=0.8, ls=":"))
    top.add_patch(Circle((ped_cpa[0], ped_cpa[1]), DEFAULT_MODEL.radius, fc="none", ec=PED, lw=0.8, ls=":"))
    top.plot(*np.stack([robot_cpa, ped_cpa]).T, color=MOMENTS["dmin"], lw=1.4,
             label=f"D_min = {np.hypot(*(robot_cpa - ped_cpa)):.2f} m (t = {t_cpa:.1f} s)")
    if metrics is not None and math.isfinite(t_pass):
        k = min(int(np.searchsorted(result.t, t_pass)), len(result) - 1)
        pair = np.stack([result.robot_xy[k], result.ped_pos[k, 0]])
        top.plot(*pair.T, color=MOMENTS["pass"], lw=1.0, ls="--", marker="s", ms=3,
                 label=f"passing, D_lat = {metrics.D_lat:.2f} m (t = {t_pass:.1f} s)")
    if tp is not None:
        value, k, j = tp
        top.plot(*result.robot_xy[k], marker="^", ms=5, color=MOMENTS["tp"], ls="none",
                 label=f"T_p = {value:.2f} s (t = {result.t[k]:.1f} s)")
        top.plot(*result.ped_pos[k, j], marker="^", ms=5, color=MOMENTS["tp"], ls="none")
    top.set_xlim(x_lo, x_hi)
    top.set_ylim(y_lo, y_hi)
    top.set_aspect("equal")
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    top.legend(loc="upper center", bbox_to_anchor=(0.5, -0.35 if top_h < 1.5 else -0.2), ncols=3, frameon=False)
    top.set_title(f"{result.scenario} · {variant_label(result.variant)} · seed {result.seed}"
                  f" (dots every {tick_every:g} s)")

    speed = fig.add_subplot(grid[1])
    speed.plot(result.t, result.robot_v, color=ROBOT, lw=1.0)
    speed.set_ylabel("robot speed v [m/s]")
    speed.set_ylim(bottom=0)
    ttc = fig.add_subplot(grid[2], sharex=speed)
    tc = np.where(np.isfinite(result.pttc), result.pttc, np.nan)
    for j in range(tc.shape[1]):
        ttc.plot(result.t, tc[:, j], color=PED, lw=1.0, alpha=1.0 if j == 0 else 0.5)
    if tp is not None:
        ttc.plot(result.t[tp[1]], tp[0], marker="^", ms=5, color=MOMENTS["tp"], ls="none")
    if isinstance(result.variant, Variant) and result.variant.uses_pttc:
        ttc.axhline(result.params.t_cr, color="0.5", ls=":", lw=0.8)
        ttc.annotate("T_cr", (result.t[-1], result.params.t_cr), fontsize=6, color="0.4", ha="right", va="bottom")
    ttc.set_ylim(0, _PTTC_TOP)
    ttc.set_ylabel("PTTC t_c [s]")
    ttc.set_xlabel("t [s]")
    for ax in (speed, ttc):
        for when, colour in ((t_pass, MOMENTS["pass"]), (t_cpa, MOMENTS["dmin"]),
                             (result.t[tp[1]] if tp else math.nan, MOMENTS["tp"])):
            if math.isfinite(when):
                ax.axvline(when, color=colour, lw=0.8, ls="--")
        ax.grid(alpha=0.25, lw=0.5)
    speed.tick_params(labelbottom=False)
    return fig
