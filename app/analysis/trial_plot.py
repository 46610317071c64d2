"""Figure of one simulated trial: top view with force arrows, speed and PTTC over time, with
the moments the metrics come from marked: the passing point (D_lat), the closest approach
(D_min) and the smallest PTTC (T_p)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from app.common.palette import FORCE_HEX  # noqa: E402
from nav_core.sim import TrialResult  # noqa: E402

# TrialResult's force field -> its colour (app.common.palette: the view's and the console's).
FORCE_COLOURS = {"f_des": FORCE_HEX["desired"], "f_soc": FORCE_HEX["social"],
                 "f_bnd": FORCE_HEX["boundary"], "force": FORCE_HEX["total"]}


def trial_figure(result: TrialResult, arrows_every: float = 0.5) -> Figure:
    """Top view (walls, paths, force arrows every ``arrows_every`` s) and time series."""
    fig = plt.figure(figsize=(11, 7), layout="constrained")
    grid = fig.add_gridspec(3, 1, height_ratios=[1.4, 1, 1])
    top = fig.add_subplot(grid[0])
    for seg in result.walls:
        top.plot(seg[:, 0], seg[:, 1], color="0.3", lw=2)
    xy = result.robot_xy
    top.plot(xy[:, 0], xy[:, 1], color="k", lw=1.5, label="robot")
    for j in range(result.ped_pos.shape[1]):
        top.plot(result.ped_pos[:, j, 0], result.ped_pos[:, j, 1], color="#ef6c00", lw=1,
                 label="pedestrian" if j == 0 else None)
    step = max(1, int(round(arrows_every / result.dt)))
    idx = np.arange(0, len(result), step)
    # Forces span 1–10⁵ N: log-scaled arrow lengths keep SFM and TSFM readable.
    for key, colour in FORCE_COLOURS.items():
        f = getattr(result, key)[idx]
        mag = np.linalg.norm(f, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            scaled = np.where(mag[:, None] > 0, f / mag[:, None] * np.log1p(mag)[:, None] * 0.15, 0)
        top.quiver(xy[idx, 0], xy[idx, 1], scaled[:, 0], scaled[:, 1], color=colour,
                   angles="xy", scale_units="xy", scale=1, width=0.002, label=key)
    top.set_aspect("equal", adjustable="datalim")
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    top.set_title(f"{result.scenario} · {result.variant.value} · seed {result.seed}"
                  "  (arrow length ∝ log(1+|f|/N))")

    speed = fig.add_subplot(grid[1])
    speed.plot(result.t, result.robot_v, label="v [m/s]")
    speed.plot(result.t, result.robot_omega, label="ω [rad/s]")
    speed.set_ylabel("robot")
    speed.legend(fontsize=8)
    ttc = fig.add_subplot(grid[2], sharex=speed)
    tc = np.where(np.isfinite(result.pttc), result.pttc, np.nan)
    ttc.plot(result.t, tc, lw=1)
    ttc.axhline(result.params.t_cr, color="0.5", ls="--", lw=1, label="T_cr")
    ttc.set_ylim(0, 10)
    ttc.set_ylabel("PTTC [s]")
    ttc.set_xlabel("t [s]")
    mark_metrics(result, top, (speed, ttc), ttc)
    ttc.legend(fontsize=8)
    top.legend(loc="upper right", fontsize=8, ncols=3)
    return fig


def metric_moments(result: TrialResult) -> dict[str, tuple[float, float]]:
    """When each marked metric happened, (t [s], value): ``D_min`` at the sample of the
    closest pedestrian distance, ``T_p`` at the sample of the smallest finite PTTC, ``passing``
    at the metrics' passing time with D_lat. Missing ones are left out (no pass: no D_lat)."""
    out: dict[str, tuple[float, float]] = {}
    d = np.linalg.norm(result.ped_pos - result.robot_xy[:, None, :], axis=-1)  # (T, N)
    d = np.where(np.isfinite(d), d, np.inf)
    if np.isfinite(d).any():
        k = int(np.argmin(d.min(axis=1)))
        out["D_min"] = (float(result.t[k]), float(d[k].min()))
    tc = np.where(np.isfinite(result.pttc) & (result.pttc > 0), result.pttc, np.inf)
    if np.isfinite(tc).any():
        k = int(np.argmin(tc.min(axis=1)))
        out["T_p"] = (float(result.t[k]), float(tc[k].min()))
    m = result.metrics
    if m is not None and m.passed:
        out["passing"] = (float(m.t_pass), float(m.D_lat))
    return out


def mark_metrics(result: TrialResult, top, series_axes, ttc_axis) -> None:
    """Draw ``metric_moments``: on the top view where the robot (and, for D_min, the
    pedestrian) was, and as a vertical line on each time axis."""
    styles = {"passing": ("#1565c0", "D_lat"), "D_min": ("#c62828", "D_min"), "T_p": ("#6a1b9a", "T_p")}
    units = {"passing": "m", "D_min": "m", "T_p": "s"}
    for key, (t, value) in metric_moments(result).items():
        colour, name = styles[key]
        rx, ry = np.interp(t, result.t, result.robot_x), np.interp(t, result.t, result.robot_y)
        label = f"{'passing, ' if key == 'passing' else ''}{name} = {value:.2f} {units[key]} (t = {t:.2f} s)"
        top.plot([rx], [ry], marker="o", ms=7, color=colour, ls="none", label=label, gid=f"mark-{key}")
        if key == "D_min":
            k = int(np.searchsorted(result.t, t))
            d = np.linalg.norm(result.ped_pos[k] - result.robot_xy[k], axis=-1)
            j = int(np.argmin(np.where(np.isfinite(d), d, np.inf)))
            top.plot([rx, result.ped_pos[k, j, 0]], [ry, result.ped_pos[k, j, 1]], color=colour, ls=":",
                     lw=1.5, gid="mark-D_min-segment")
        for ax in series_axes:
            ax.axvline(t, color=colour, ls=":", lw=1)
        if key == "T_p":
            ttc_axis.plot([t], [value], marker="o", color=colour, ls="none", gid="mark-T_p-pttc")

