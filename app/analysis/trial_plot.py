"""Figure of one simulated trial: top view with force arrows, speed and PTTC over time."""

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
    top.legend(loc="upper right", fontsize=8, ncols=3)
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
    ttc.legend(fontsize=8)
    return fig

