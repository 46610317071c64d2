"""The tidy trial table every repeated-measures statistic starts from.

One row per trial that counts (participant, variant, round, position in round, the
preceding variant, the five metrics and four ratings), validated once here so the
tests, models and reports downstream never meet a malformed value. Built from the
console's trials (``from_trials``), its CSV export or ``pedsafe campaign``'s
``trials.csv`` (``from_records``: rows as ``csv.DictReader`` gives them). Pure: no
file is read here. A problem is a ``TableError`` whose one-line message names the
column or the row (data rows are numbered from 1, the header is line 1 of a file,
so data row r is file line r + 1).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np
import pandas as pd

from app.analysis.paper_stats import LABELS, METRIC_STATES, METRICS, RATED_STATE, RATINGS, VARIANTS
from app.study.protocol import STATES

MEASURES: tuple[str, ...] = METRICS + RATINGS
UNITS: dict[str, str] = {"T_p": "s", "v_vic": "m/s", "D_min": "m", "D_lat": "m", "rho_max": "1/m",
                         **{k: "1–5" for k in RATINGS}}
# The 2×2 design: PTTC term on/off × prediction on/off, effect-coded (−½, +½) so that
# a model's main effects are averages over the other factor.
FACTORS: dict[str, tuple[float, float]] = {"SFM": (-0.5, -0.5), "TSFM": (0.5, -0.5),
                                           "PSFM": (-0.5, 0.5), "PTSFM": (0.5, 0.5)}
LETTERS = tuple("ABCDEFGH")


class TableError(ValueError):
    """The input is not a trial table; the message names the column or row."""


class Naming(StrEnum):
    """How variants are named in a table: by the paper's names or by blinding letters."""

    NAMES = "names"
    LETTERS = "letters"


@dataclass(frozen=True)
class TidyTable:
    """One row per counted trial. ``frame`` columns: participant, variant, order, round,
    position (1-based within round), previous (the participant's preceding variant, ""
    for their first trial), pttc, prediction (±½; NaN when blinded), the metrics and
    ratings (NaN where the trial does not count for that measure), simulated."""

    frame: pd.DataFrame
    naming: Naming
    simulated: bool

    @property
    def blinded(self) -> bool:
        return self.naming is Naming.LETTERS

    @property
    def participants(self) -> list[str]:
        return sorted(self.frame["participant"].unique())

    @property
    def variants(self) -> list[str]:
        present = set(self.frame["variant"])
        order = VARIANTS if not self.blinded else LETTERS
        return [v for v in order if v in present]

    def has(self, key: str) -> bool:
        return key in self.frame and bool(self.frame[key].notna().any())


# ----------------------------------------------------------------------------- parsing


_ALIASES = {"participant": ("participant", "participant_code"), "order": ("order", "index")}


def _pick(columns: Iterable[str], name: str) -> str | None:
    cols = set(columns)
    return next((c for c in _ALIASES.get(name, (name,)) if c in cols), None)


def _number(text: Any, column: str, row: int) -> float:
    if text is None:
        return math.nan
    if isinstance(text, bool):
        return float(text)
    if isinstance(text, (int, float, np.integer, np.floating)):
        return float(text)
    s = str(text).strip()
    if s == "" or s.lower() in ("nan", "none", "null"):
        return math.nan
    try:
        return float(s)
    except ValueError:
        raise TableError(f"row {row}, column {column}: not a number ({s!r})") from None


def _integer(text: Any, column: str, row: int) -> int:
    v = _number(text, column, row)
    if not math.isfinite(v) or v != int(v) or v < 1:
        raise TableError(f"row {row}, column {column}: expected a whole number >= 1, got {text!r}")
    return int(v)


def _variant_column(records: Sequence[Mapping[str, Any]], columns: set[str]) -> tuple[list[str], Naming]:
    names = [str(r.get("variant") or "").strip() for r in records] if "variant" in columns else []
    codes = [str(r.get("variant_code") or "").strip() for r in records] if "variant_code" in columns else []
    if not names and not codes:
        raise TableError("column variant: missing (neither variant nor variant_code)")
    if names and all(names):
        chosen = names
    elif names and any(names):
        row = next(i for i, n in enumerate(names, 1) if not n)
        raise TableError(f"row {row}, column variant: empty while other rows name their variant")
    elif codes and all(codes):
        chosen = codes
    else:
        col = "variant_code" if codes else "variant"
        row = next(i for i, n in enumerate(codes or names, 1) if not n)
        raise TableError(f"row {row}, column {col}: empty")
    is_name = [v.upper() in VARIANTS for v in chosen]
    is_letter = [v.upper() in LETTERS for v in chosen]
    for i, v in enumerate(chosen, 1):
        if not (is_name[i - 1] or is_letter[i - 1]):
            raise TableError(f"row {i}, column variant: unknown variant {v!r} "
                             f"(expected {', '.join(VARIANTS)} or blinding letters A–H)")
    if any(is_name) and any(is_letter):
        first = next(i for i, x in enumerate(is_letter, 1) if x)
        raise TableError(f"column variant: mixes variant names and blinding letters (row {first}: "
                         f"{chosen[first - 1]!r}); analyse a blinded or an unblinded export, not both")
    return [v.upper() for v in chosen], Naming.NAMES if any(is_name) else Naming.LETTERS


def from_records(records: Sequence[Mapping[str, Any]]) -> TidyTable:
    """A ``TidyTable`` from flat rows (the console's ``trials.csv`` or a campaign's).

    Required columns: participant (or participant_code), order (or index), round,
    variant (or variant_code, for a blinded export). Optional: state (without it every
    row counts as a finished trial), the metrics, the ratings (1–5), simulated.
    """
    if not records:
        raise TableError("the table is empty (no data rows)")
    columns = set(records[0])
    for name in ("participant", "order", "round"):
        if _pick(columns, name) is None:
            raise TableError(f"column {name}: missing (columns are {', '.join(sorted(columns)) or 'none'})")
    if not any(k in columns for k in MEASURES):
        raise TableError(f"no measure columns: expected some of {', '.join(MEASURES)}")
    pcol, ocol = _pick(columns, "participant") or "participant", _pick(columns, "order") or "order"
    variants, naming = _variant_column(records, columns)
    out = []
    for i, (rec, variant) in enumerate(zip(records, variants), 1):
        state = str(rec.get("state") or "finished").strip()
        if state not in STATES:
            raise TableError(f"row {i}, column state: unknown state {state!r}")
        participant = str(rec.get(pcol) or "").strip()
        if not participant:
            raise TableError(f"row {i}, column {pcol}: empty")
        row: dict[str, Any] = {"participant": participant, "variant": variant,
                               "order": _integer(rec.get(ocol), ocol, i),
                               "round": _integer(rec.get("round"), "round", i), "state": state,
                               "simulated": bool(_number(rec.get("simulated"), "simulated", i) == 1)
                               if "simulated" in columns else False}
        for key in METRICS:
            row[key] = _number(rec.get(key), key, i) if key in columns else math.nan
        for key in RATINGS:
            v = _number(rec.get(key), key, i) if key in columns else math.nan
            if not math.isnan(v) and (v != int(v) or not 1 <= v <= 5):
                raise TableError(f"row {i}, column {key}: rating {v:g} is not a whole number in 1–5")
            row[key] = v
        out.append(row)
    return _build(out, naming)


def paper_design(rows: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """The rows of the paper's 2×2 design (PTTC term × prediction): a trial of a navigator
    of one's own (a variant named, but not one of the paper's four; nav_core.navigators)
    is left out of the repeated-measures analysis, whose model needs those two factors.
    The per-variant summaries (app.analysis.paper_stats, a campaign's summary) keep it.
    Blinded rows (no variant name) are all kept: their letters say nothing of the design."""
    return [r for r in rows if not (r.get("variant") and str(r["variant"]).upper() not in VARIANTS)]


def from_trials(trials: Sequence[Mapping[str, Any]]) -> TidyTable:
    """A ``TidyTable`` from the console's trial dicts (as ``app.analysis.paper_stats`` takes
    them, with ``round``): participant_code, order, round, variant or variant_code, state,
    metrics, ratings, simulated."""
    records = []
    for tr in trials:
        rec = {"participant": tr.get("participant_code"), "order": tr.get("order"),
               "round": tr.get("round"), "variant": tr.get("variant") or "",
               "variant_code": tr.get("variant_code") or "", "state": tr.get("state"),
               "simulated": int(bool(tr.get("simulated")))}
        rec.update({k: (tr.get("metrics") or {}).get(k) for k in METRICS})
        rec.update({k: (tr.get("ratings") or {}).get(k) for k in RATINGS})
        records.append(rec)
    if not records:
        return _build([], Naming.NAMES)
    return from_records(records)


def _build(rows: list[dict[str, Any]], naming: Naming) -> TidyTable:
    cols = ["participant", "variant", "order", "round", "state", "simulated", *MEASURES]
    df = pd.DataFrame(rows, columns=cols)
    dup = df.duplicated(["participant", "order"], keep="first")
    if dup.any():
        i = int(np.flatnonzero(dup.to_numpy())[0]) + 1
        raise TableError(f"row {i}, column order: participant {df.participant.iat[i - 1]} "
                         f"has two trials at order {df.order.iat[i - 1]}")
    simulated = bool(df["simulated"].any())
    df = df.sort_values(["participant", "order"], kind="stable").reset_index(drop=True)
    # The preceding variant is the one the participant met just before, whether or not
    # that trial counts (an aborted pass still primes the next one).
    df["previous"] = df.groupby("participant")["variant"].shift(1).fillna("")
    counts_metrics = df["state"].isin(METRIC_STATES)
    df.loc[~counts_metrics, list(METRICS)] = math.nan
    rated = (df["state"] == RATED_STATE) & df[list(RATINGS)].notna().all(axis=1)
    df.loc[~rated, list(RATINGS)] = math.nan
    # Position in round as scheduled, counted before dropping the trials that do not count.
    df["position"] = df.groupby(["participant", "round"])["order"].rank(method="first").astype(int)
    df = df[counts_metrics].reset_index(drop=True)
    if naming is Naming.NAMES:
        df["pttc"] = [FACTORS[v][0] for v in df["variant"]]
        df["prediction"] = [FACTORS[v][1] for v in df["variant"]]
    else:
        df["pttc"] = math.nan
        df["prediction"] = math.nan
    return TidyTable(df, naming, simulated)


def label(key: str) -> str:
    """The measure's label with its unit (ratings: the 1–5 scale)."""
    return LABELS.get(key, key)


def paper_trials(table: TidyTable) -> list[dict[str, Any]]:
    """The table's trials as ``app.analysis.paper_stats.compute_results`` takes them
    (for the paper's pooled Table II beside the per-participant analysis)."""
    out = []
    for row in table.frame.itertuples(index=False):
        rec = row._asdict()
        ratings = {k: rec[k] for k in RATINGS}
        out.append({"participant_code": rec["participant"], "order": rec["order"],
                    "variant": None if table.blinded else rec["variant"],
                    "variant_code": rec["variant"] if table.blinded else None,
                    "state": rec["state"], "simulated": table.simulated,
                    "metrics": {k: rec[k] for k in METRICS if not math.isnan(rec[k])},
                    "ratings": ratings if not any(math.isnan(v) for v in ratings.values()) else None})
    return out
