"""``pedsafe campaign``: the paper's study design, simulated (default 10 × 4 × 5 trials)."""

from __future__ import annotations

import csv
import dataclasses
import json
import sys
import time
from pathlib import Path

from tqdm import tqdm

from app.commands.common import (
    add_navigator_option,
    add_params_option,
    add_ped_params_option,
    add_sim_model_options,
    int_in,
    load_navigator_arg,
    load_params,
    load_ped_params,
    sim_model,
)
from nav_core.params import Variant
from nav_core.scenarios import SCENARIOS


def add_parser(sub) -> None:
    p = sub.add_parser("campaign", help="simulate a whole counterbalanced study")
    p.add_argument("--participants", type=int_in(1), default=10)
    p.add_argument("--repeats", type=int_in(1), default=5, help="trials per variant and participant")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scenario", default="facing", choices=SCENARIOS)
    p.add_argument("--workers", type=int_in(1), default=None, help="processes (default: all cores)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--no-report", action="store_true",
                   help="skip the repeated-measures analysis report (trials, summary and fig4 only)")
    add_params_option(p)
    add_sim_model_options(p)
    add_ped_params_option(p)
    add_navigator_option(p, repeat=True)
    p.set_defaults(run=run)


def custom_navigators(specs: list[str] | None) -> dict[str, str]:
    """``{label: spec}`` of the ``--navigator`` options: each loads (a bad one is a one-line
    error before any trial runs) and its label (nav_core.navigators.navigator_name) is unique
    and not one of the paper's four."""
    from nav_core.navigators import PAPER_VARIANTS, navigator_name

    out: dict[str, str] = {}
    for spec in specs or ():
        label = navigator_name(load_navigator_arg(spec))
        if label in PAPER_VARIANTS or label in out:
            raise ValueError(f"--navigator: {spec} is labelled {label!r}, which is already a variant "
                             "(give the navigator another name attribute)")
        out[label] = spec
    return out


def run(args) -> int:
    from app.analysis.campaign import METRICS, ordered_variants, plan_campaign, run_campaign, summarize

    if args.out.exists() and not args.out.is_dir():
        raise ValueError(f"--out: {args.out} exists and is not a directory")
    params = load_params(args.params)
    sim = sim_model(args)
    ped = load_ped_params(args.ped_params)
    navigators = custom_navigators(args.navigator)
    plan = plan_campaign(args.participants, args.repeats, args.seed,
                         variants=[v.value for v in Variant] + list(navigators))
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    with tqdm(total=len(plan), desc="trials", unit="trial", file=sys.stderr) as bar:
        rows = run_campaign(plan, args.scenario, params, args.seed, args.workers,
                            progress=bar.update, navigators=navigators, ped=ped, sim=sim)
    elapsed = time.perf_counter() - started

    write_csv(args.out / "trials.csv", rows)
    summary = summarize(rows)
    write_csv(args.out / "summary.csv", summary)
    (args.out / "summary.json").write_text(json.dumps(
        {"participants": args.participants, "repeats": args.repeats, "seed": args.seed,
         "scenario": args.scenario, "sensing": sim.sensing.value, "base": sim.base_name,
         "navigators": navigators,
         "ped_params": {"model": dataclasses.asdict(ped.model),
                        "traits": dict(ped.traits)}, "trials": len(rows), "wall_time_s": round(elapsed, 2),
         "collisions": sum(r["collided"] for r in rows), "summary": summary},
        indent=2, allow_nan=False, default=str).replace("NaN", "null"))
    write_figure(args.out, rows)
    report = None if args.no_report else write_analysis(args.out, rows, args.seed)

    print(f"{len(rows)} trials in {elapsed:.1f} s, {sum(r['collided'] for r in rows)} collisions"
          f" → {args.out}/trials.csv, summary.csv, fig4.png, fig4.svg" + (f", {report.name}" if report else ""))
    print(f"{'metric':>8} " + " ".join(f"{v:>18}" for v in ordered_variants(rows)))
    for key in METRICS:
        cells = [s for s in summary if s["metric"] == key]
        print(f"{key:>8} " + " ".join(f"{c['median']:>8.3f} (IQR {c['iqr']:.2f})" for c in cells))
    return 0


def write_analysis(out: Path, rows: list[dict], seed: int) -> Path:
    """The repeated-measures analysis of the campaign (as ``pedsafe analyze`` writes it)."""
    from app.analysis.analyze import analyze
    from app.analysis.tidy import from_records, paper_design
    from app.commands.analyze import write_report

    # The report's model is the paper's 2×2; a --navigator variant is in summary.csv and fig4.
    table = from_records([{**r, "simulated": 1} for r in paper_design(rows)])
    result = analyze(table, seed=seed).as_dict()
    return write_report(out, table, result, source="pedsafe campaign")[0]


def write_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def write_figure(out: Path, rows: list[dict]) -> None:
    """Box/violin plots of the five metrics per variant, like the paper's Fig. 4."""
    import numpy as np

    from app.analysis.campaign import METRICS, ordered_variants
    from app.analysis.figures import figure_bytes, metric_boxplots

    variants = ordered_variants(rows)
    table = {v: {k: np.array([r[k] for r in rows if r["variant"] == v], float) for k in METRICS}
             for v in variants}
    fig = metric_boxplots(table, METRICS, title="Simulated campaign (pedsafe)", simulated=True)
    (out / "fig4.png").write_bytes(figure_bytes(fig, "png"))
    (out / "fig4.svg").write_bytes(figure_bytes(fig, "svg"))
