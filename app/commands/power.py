"""``pedsafe power --out DIR``: simulated power of a study against its participant count.

The effect and the variance components come from ``--pilot`` (the trials of a
``pedsafe campaign`` or ``pedsafe sweep``) or are given; see app.sweep.power.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from app.commands.common import int_in, positive_up_to
from app.commands.sweep import add_executor_options, executor_of


def _counts(text: str) -> list[int]:
    import argparse

    try:
        values = sorted({int(x) for x in text.split(",") if x.strip()})
    except ValueError:
        values = []
    if not values or values[0] < 2:
        raise argparse.ArgumentTypeError(f"expected participant counts >= 2 like 6,8,10, got {text!r}")
    return values


def add_parser(sub) -> None:
    from app.sweep.power import ANALYSES

    p = sub.add_parser("power", help="simulated power against the number of participants")
    p.add_argument("--pilot", type=Path, metavar="FILE",
                   help="trials.parquet or trials.csv of a campaign or sweep (its --run only)")
    p.add_argument("--run", dest="pilot_run", type=int_in(0), default=0,
                   help="with a sweep's pilot: which campaign (its run column)")
    p.add_argument("--metric", default="T_p", choices=("T_p", "v_vic", "D_min", "D_lat", "rho_max",
                                                        "duration", "path_length"))
    p.add_argument("--compare", default="SFM:PSFM", metavar="A:B",
                   help="the two variants compared (default SFM:PSFM)")
    p.add_argument("--effect", type=float, default=None, help="assumed effect B − A (metric units)")
    p.add_argument("--sd-participant", type=float, default=None)
    p.add_argument("--sd-residual", type=float, default=None)
    p.add_argument("--participants", type=_counts, default=[6, 8, 10, 12, 16, 20, 24])
    p.add_argument("--repeats", type=int_in(1), default=5)
    p.add_argument("--studies", type=int_in(10), default=400, help="simulated studies per count")
    p.add_argument("--alpha", type=positive_up_to(0.5, "alpha"), default=0.05)
    p.add_argument("--analysis", choices=sorted(ANALYSES), default="participant-wilcoxon")
    p.add_argument("--seed", type=int_in(0), default=0)
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    add_executor_options(p)
    p.set_defaults(run=run)


def read_trials(path: Path, run: int) -> list[dict]:
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    if not path.is_file():
        raise ValueError(f"--pilot: {path} is not a readable file")
    table = pq.read_table(path) if path.suffix == ".parquet" else pacsv.read_csv(path)
    rows = table.to_pylist()
    if rows and "run" in rows[0]:
        rows = [r for r in rows if r["run"] == run]
        if not rows:
            raise ValueError(f"--run: {path} has no campaign {run}")
    return rows


def run(args) -> int:
    from app.sweep.power import EffectModel, estimate_model, plan_power, power_curve

    a, _, b = args.compare.partition(":")
    variants = ("SFM", "TSFM", "PSFM", "PTSFM")
    if a not in variants or b not in variants or a == b:
        raise ValueError(f"--compare: expected two different variants A:B, got {args.compare!r}")
    given = {"effect": args.effect, "sd_participant": args.sd_participant,
             "sd_residual": args.sd_residual}
    for name in ("sd_participant", "sd_residual"):
        if given[name] is not None and not (math.isfinite(given[name]) and given[name] >= 0):
            raise ValueError(f"--{name.replace('_', '-')}: must be a finite number >= 0")
    if args.pilot is not None:
        pilot = estimate_model(read_trials(args.pilot, args.pilot_run), args.metric, a, b)
        model = EffectModel(pilot.baseline, *(given[k] if given[k] is not None else getattr(pilot, k)
                                              for k in ("effect", "sd_participant", "sd_residual")))
    else:
        missing = [k for k, v in given.items() if v is None]
        if missing:
            raise ValueError(f"--{missing[0].replace('_', '-')}: required without --pilot")
        model = EffectModel(0.0, **given)
    tasks = plan_power(model, args.participants, args.studies, args.repeats, args.analysis,
                       args.metric, a, b, args.seed)
    executor = executor_of(args)
    try:
        curve = power_curve(tasks, executor, args.alpha)
    finally:
        executor.close()
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "power.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(curve[0]))
        writer.writeheader()
        writer.writerows(curve)
    write_plot(args.out / "power.png", curve, args, model, a, b)
    print(f"{args.metric}, {a} vs {b}: effect {model.effect:.3g}, sd participant "
          f"{model.sd_participant:.3g}, sd residual {model.sd_residual:.3g}; "
          f"{args.analysis}, alpha {args.alpha:g}, {args.repeats} repeats")
    print(f"{'participants':>12} {'power':>6} {'95 % CI':>14}")
    for row in curve:
        print(f"{row['participants']:>12} {row['power']:>6.2f} "
              f"[{row['ci_low']:.2f}, {row['ci_high']:.2f}]")
    enough = next((r["participants"] for r in curve if r["power"] >= 0.8), None)
    print(f"80 % power from {enough} participants" if enough else
          "80 % power not reached in the counts tried")
    print(f"→ {args.out}/power.csv, power.png")
    return 0


def write_plot(path: Path, curve: list[dict], args, model, a: str, b: str) -> None:
    from matplotlib.figure import Figure

    from app.analysis.figures import figure_bytes

    fig = Figure(figsize=(6, 3.6), layout="constrained")
    ax = fig.add_subplot()
    n = [r["participants"] for r in curve]
    ax.fill_between(n, [r["ci_low"] for r in curve], [r["ci_high"] for r in curve], alpha=0.25)
    ax.plot(n, [r["power"] for r in curve], "-o")
    ax.axhline(0.8, color="gray", ls="--", lw=1)
    ax.set_ylim(0, 1)
    ax.set_xlabel("participants")
    ax.set_ylabel(f"power (alpha {args.alpha:g})")
    ax.set_title(f"{args.metric}: {a} vs {b}, effect {model.effect:.3g}, {args.repeats} repeats "
                 f"({args.analysis}; SIMULATED)", fontsize=9)
    path.write_bytes(figure_bytes(fig, "png"))
