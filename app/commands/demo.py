"""``pedsafe demo``: fill a study with a simulated campaign, so the results page has data at once.

10 simulated participants (codes SIM-01 ...) × the study's variants × repeats, in
the same counterbalanced schedules a live study uses. Each trial runs in the
embedded simulator (``nav_core.sim.run_trial``, the world SimLink wraps) with the
participant's pedestrian traits, is saved as a series file in the live format,
gets its metrics from that file exactly as a live trial does, and goes through
the live state machine (armed -> running -> finished -> rated).

The ratings are SIMULATED by a toy model, not by people: for each trial a latent
impression (participant leniency + trial mood) plus item-specific effects of the
measured metrics (comfort and distance rise with D_min, smoothness falls with
ρ_max, speed comfort falls with v_vic near the pedestrian), plus noise, rounded
to 1..5. It exists to exercise the statistics, not to predict people. The study,
participants, trials and ratings are all flagged simulated, and the results and
figures say so.
"""

from __future__ import annotations

import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from app.commands.common import int_in
from app.study.protocol import EndReason


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="fill a study with a simulated campaign (labelled simulated)")
    p.add_argument("--data", type=Path, required=True, metavar="DIR",
                   help="an empty or new data directory (then: pedsafe serve --data DIR)")
    p.add_argument("--participants", type=int_in(1), default=10)
    p.add_argument("--repeats", type=int_in(1), default=5, help="trials per variant and participant")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int_in(1), default=None, help="processes (default: all cores)")
    p.set_defaults(run=run)


BATCH = 25


def simulate(jobs: list[tuple[str, str, dict[str, Any], Any, int]]) -> list[dict[str, Any]]:
    """Trials of one variant and parameter set, run in lockstep in the simulator, as
    series dicts in the live format (app/store/series.py)."""
    from nav_core.params import Params, Variant
    from nav_core.sim import TrialSpec, run_trials

    scenario, variant, params, _, _ = jobs[0]
    specs = [TrialSpec(scenario, traits, seed) for _, _, _, traits, seed in jobs]
    return [_series(r) for r in run_trials(specs, Variant(variant), Params.from_mapping(params))]


def _series(r) -> dict[str, Any]:
    pttc = np.asarray(r.pttc, float).reshape(len(r.t), -1)
    pttc_min = np.min(pttc, axis=1, initial=np.inf)
    nan = np.full(len(r.t), np.nan)
    return {
        "t": np.asarray(r.t, float), "robot_xy": r.robot_xy, "robot_theta": r.robot_theta,
        "robot_v": r.robot_v, "robot_omega": r.robot_omega, "v_cmd": r.v_cmd, "omega_cmd": r.omega_cmd,
        "ped_xy": r.ped_pos, "ped_vel": r.ped_vel, "tracked_xy": r.ped_pos, "force": r.force,
        "f_des": r.f_des, "s": r.s, "pttc_min": pttc_min, "compute_s": nan, "period_s": nan,
        "walls": np.asarray(r.walls, float).reshape(-1, 2, 2), "goal": np.asarray(r.goal, float),
        "start": np.array([r.robot_x[0], r.robot_y[0]]),
        "_reached_goal": bool(r.reached_goal), "_collided": bool(r.collided),
    }


def simulated_ratings(metrics: dict[str, Any] | None, leniency: float, rng: np.random.Generator) -> dict[str, int]:
    """The toy rating model of the module docstring (SIMULATED)."""
    m = metrics or {}

    def val(key: str, default: float) -> float:
        x = m.get(key)
        return default if x is None or not math.isfinite(float(x)) else float(x)

    d_min, rho, v_vic = val("D_min", 1.0), val("rho_max", 1.0), val("v_vic", 1.0)
    mood = rng.normal(0.0, 0.55)
    effects = {
        "comfort": 1.0 * math.tanh((d_min - 1.0) / 0.35),
        "smoothness": -0.9 * math.tanh((rho - 1.5) / 1.5),
        "distance": 1.2 * math.tanh((d_min - 1.0) / 0.3),
        "speed": -0.8 * math.tanh((v_vic - 1.0) / 0.5),
    }
    return {k: int(np.clip(round(3.6 + leniency + mood + e + rng.normal(0.0, 0.45)), 1, 5))
            for k, e in effects.items()}


def run(args) -> int:
    from tqdm import tqdm

    from app.analysis.campaign import participant_traits, variant_batches
    from app.lab.series_keeper import compute_metrics
    from app.store.repository import Store
    from app.store.series import save_series

    if args.data.exists() and not args.data.is_dir():
        raise ValueError(f"--data: {args.data} exists and is not a directory")
    store = Store.open(args.data)
    try:
        if store.participants():
            raise ValueError(f"--data: {args.data} already holds a study with "
                             f"{len(store.participants())} participants; use a new directory")
        store.set_simulated(True)
        store.update_study({"repeats": args.repeats})
        settings = store.study()["settings"]
        rng = np.random.default_rng([args.seed, 0xD3E0])
        jobs, leniency = [], {}
        for i in range(args.participants):
            person = dict(code=f"SIM-{i + 1:02d}", age=int(rng.integers(20, 60)),
                          gender=str(rng.choice(["female", "male", "diverse", "undisclosed"],
                                                p=[0.45, 0.45, 0.05, 0.05])),
                          experience=str(rng.choice(["none", "some", "regular"], p=[0.3, 0.5, 0.2])),
                          trust=int(np.clip(round(rng.normal(4.0, 0.5)), 1, 5)), consent=True)
            p = store.add_participant(person, simulated=True)
            leniency[p.id] = float(rng.normal(0.0, 0.45))
            traits = participant_traits(args.seed, i)
            for tr in store.trials(p.id):
                jobs.append((tr, (settings["scenario"], tr.variant, settings["params"][tr.variant],
                                  traits, tr.seed)))
        # One lockstep batch per variant (and at most BATCH trials), spread over the pool.
        chunks = variant_batches([tr.variant for tr, _ in jobs], BATCH)
        workers = args.workers or os.cpu_count() or 1
        started = time.perf_counter()
        with ProcessPoolExecutor(max_workers=workers) as pool, \
                tqdm(total=len(jobs), desc="simulated trials", unit="trial", file=sys.stderr) as bar:
            results = pool.map(simulate, [[jobs[i][1] for i in chunk] for chunk in chunks])
            for chunk, batch in zip(chunks, results):
                for i, series in zip(chunk, batch):
                    tr = jobs[i][0]
                    _record(store, tr, series, leniency[tr.participant_id], rng,
                            compute_metrics, save_series)
                bar.update(len(chunk))
        elapsed = time.perf_counter() - started
    finally:
        store.close()
    print(f"pedsafe demo: {len(jobs)} SIMULATED trials ({args.participants} simulated participants, "
          f"simulated ratings) in {elapsed:.0f} s -> {args.data}")
    print(f"  next: pedsafe serve --data {args.data}  and open /results.html")
    return 0


def _record(store, tr, series, leniency, rng, compute_metrics, save_series) -> None:
    tid = tr.id
    reached = series.pop("_reached_goal")
    series.pop("_collided")
    params = store.study()["settings"]["params"][tr.variant]
    import json

    series["meta"] = json.dumps({"trial_id": tid, "participant_code": tr.participant_code,
                                 "variant_code": tr.variant_code, "variant": tr.variant,
                                 "params": params, "simulated": True, "ground_truth_pedestrians": True,
                                 "source": "pedsafe demo: nav_core.sim.run_trials"})
    now = time.time()
    store.transition(tid, "arm", armed_at=now, params=params, simulated=True)
    store.transition(tid, "start", started_at=now)
    path = save_series(store.series_dir / f"{store.file_stem(tid)}.npz", series)
    try:
        metrics, error = compute_metrics(series), None
    except Exception as exc:  # kept, with the reason, like a live trial
        metrics, error = None, f"{type(exc).__name__}: {exc}"
    store.transition(tid, "finish", ended_at=now + float(series["t"][-1]),
                     end_reason=EndReason.GOAL if reached else EndReason.TIMEOUT,
                     series_path=str(path.relative_to(store.data_dir)), metrics=metrics, metrics_error=error)
    store.rate(tid, simulated_ratings(metrics, leniency, rng), simulated=True)
