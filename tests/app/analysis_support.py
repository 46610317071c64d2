"""Synthetic study tables for the analysis tests: the Williams schedule, participant
intercepts, a planted PTTC effect on T_p and on the ratings (imported explicitly)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from app.analysis.campaign import plan_campaign

VARIANTS = ("SFM", "TSFM", "PSFM", "PTSFM")
CODES = {"SFM": "C", "TSFM": "A", "PSFM": "D", "PTSFM": "B"}
RATING_KEYS = ("comfort", "smoothness", "distance", "speed")


def records(participants: int = 8, repeats: int = 3, seed: int = 0, *, blinded: bool = False,
            effect: float = 0.5, ratings: bool = True) -> list[dict]:
    """Rows as the console's CSV export gives them (strings are parsed by the table)."""
    rng = np.random.default_rng(seed)
    u = rng.normal(0, 1, participants)
    out = []
    for p in plan_campaign(participants, repeats, seed, VARIANTS):
        pttc = "T" in p.variant
        rec = {"participant": f"S{p.participant + 1:02d}", "order": p.order, "round": p.round,
               "variant": CODES[p.variant] if blinded else p.variant,
               "state": "rated" if ratings else "finished",
               "T_p": 2 + u[p.participant] + effect * pttc + rng.normal(),
               "v_vic": 0.5 + 0.1 * rng.normal(), "D_min": 1 + 0.2 * rng.normal(),
               "D_lat": 0.8 + 0.2 * rng.normal(), "rho_max": abs(rng.normal())}
        base = 3 + 0.5 * u[p.participant] + 0.6 * pttc
        for k in RATING_KEYS:
            rec[k] = int(np.clip(np.round(base + rng.normal()), 1, 5)) if ratings else ""
        out.append(rec)
    return out


def write_csv(path: Path, rows: list[dict]) -> Path:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return path


def medians_by_hand(rows: list[dict], key: str, variant: str) -> dict[str, float]:
    """Per participant, the median of ``key`` over their trials of ``variant`` (plain loops)."""
    acc: dict[str, list[float]] = {}
    for r in rows:
        if r["variant"] == variant and r[key] != "":
            acc.setdefault(r["participant"], []).append(float(r[key]))
    return {p: float(np.median(v)) for p, v in acc.items()}
