"""``pedsafe calibrate --variant V --out DIR``: search V's parameters under constraints.

Writes ``DIR/params.toml`` (read back by ``--params`` and by the console's study
settings) and ``DIR/calibration.md`` (what changed, the training and held-out scores
next to Table I's).  See docs/sweeps.md.
"""

from __future__ import annotations

import math
from pathlib import Path

from app.commands.common import add_params_option, int_in, load_params, variant_arg
from app.commands.sweep import add_executor_options, executor_of
from nav_core import params_to_toml
from nav_core.scenarios import SCENARIOS


def add_parser(sub) -> None:
    p = sub.add_parser("calibrate", help="search a variant's parameters under constraints")
    p.add_argument("--variant", type=variant_arg, required=True)
    p.add_argument("--objective", default="max:T_p",
                   help="max:KEY or min:KEY on the campaign's median (default max:T_p)")
    p.add_argument("--constraint", action="append", default=None, metavar="KEY>=X",
                   help="KEY>=X or KEY<=X on a median, or contacts<=0 (repeatable; "
                        "default: contacts<=0)")
    p.add_argument("--search", action="append", default=None, metavar="FIELD=LO:HI",
                   help="a Params field and its range (repeatable; default per variant)")
    p.add_argument("--trials", type=int_in(1), default=20, help="candidates tried (default 20)")
    p.add_argument("--participants", type=int_in(1), default=4)
    p.add_argument("--repeats", type=int_in(1), default=2)
    p.add_argument("--holdout", type=int_in(1), default=2,
                   help="held-out campaigns (other seeds) scoring the winner and Table I")
    p.add_argument("--seed", type=int_in(0), default=0)
    p.add_argument("--scenario", default="facing", choices=SCENARIOS)
    p.add_argument("--pedestrian", default="anticipating",
                   choices=("anticipating", "helbing", "oblivious"))
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    add_params_option(p)
    add_executor_options(p)
    p.set_defaults(run=run)


def run(args) -> int:
    from app.sweep.calibrate import Constraint, Objective, calibrate, parse_space
    from app.sweep.spec import Pedestrian

    variant = args.variant.value
    objective = Objective.parse(args.objective)
    constraints = [Constraint.parse(c) for c in (args.constraint or ["contacts<=0"])]
    space = parse_space(args.search or [], variant)
    base = load_params(args.params)
    if args.out.exists() and not args.out.is_dir():
        raise ValueError(f"--out: {args.out} exists and is not a directory")
    executor = executor_of(args)
    try:
        result = calibrate(variant, objective, constraints, space, executor, trials=args.trials,
                           participants=args.participants, repeats=args.repeats, seed=args.seed,
                           holdout=args.holdout, base=base,
                           pedestrian=Pedestrian(args.pedestrian), scenario=args.scenario)
    finally:
        executor.close()
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "params.toml").write_text(params_to_toml(result.best, args.variant))
    (args.out / "calibration.md").write_text(render(result, objective, constraints, args))
    print(f"{variant}: " + ", ".join(f"{k} {a:g} → {b:g}" for k, (a, b) in result.changed.items())
          + ("" if result.feasible else " (NO candidate met every constraint)"))
    print(f"params → {args.out}/params.toml, report → {args.out}/calibration.md")
    return 0


def _mean(scores: list[dict], key: str) -> float:
    values = [s[key] for s in scores if not math.isnan(s[key])]
    return sum(values) / len(values) if values else math.nan


def render(result, objective, constraints, args) -> str:
    """calibration.md: the search, what changed, training vs held-out vs Table I."""
    key = objective.key
    lines = [f"# Calibration of {result.variant} (simulated)", "",
             f"Objective: {'maximise' if objective.maximize else 'minimise'} the median {key} "
             f"of a campaign of {args.participants} simulated participants × {args.repeats} "
             f"repeats (scenario `{args.scenario}`, pedestrian `{args.pedestrian}`), "
             f"subject to: {', '.join(map(str, constraints))}.",
             f"{len(result.history)} candidates (optuna TPE, seed {args.seed}); "
             f"{sum(h[2] for h in result.history)} met every constraint."
             + ("" if result.feasible else " **None did: the least bad is reported.**"), "",
             "| parameter | Table I | calibrated |", "|---|---|---|"]
    lines += [f"| `{k}` | {a:g} | {b:.4g} |" for k, (a, b) in result.changed.items()]
    lines += ["", "| | " + " | ".join(c.key for c in constraints if c.key != key) + f" | {key} |",
              "|---|" + "---|" * (1 + sum(c.key != key for c in constraints))]
    keys = [c.key for c in constraints if c.key != key] + [key]
    rows = [("calibrated, training seed", [result.train]),
            (f"calibrated, {len(result.held_out)} held-out campaigns (mean)", result.held_out),
            (f"Table I, {len(result.table_one_held_out)} held-out campaigns (mean)",
             result.table_one_held_out)]
    for label, scores in rows:
        lines.append(f"| {label} | " + " | ".join(f"{_mean(scores, k):.4g}" for k in keys) + " |")
    lines += ["", "`params.toml` holds every parameter (Table I where not searched); "
              "`pedsafe sim|campaign --params params.toml` and the console's study settings "
              "accept it.", ""]
    return "\n".join(lines)
