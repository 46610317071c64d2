"""A stored trial as MCAP bytes: its series file, its start time and its row's metadata.

Shared by ``GET /api/trials/{id}/trial.mcap`` and ``pedsafe export TRIAL --mcap``. The
file tells no more than the series file does: while the study is blinded the variant's
name and parameters are left out (only its letter code goes in).
"""

from __future__ import annotations

import io
from typing import Any

from app.store.repository import Store
from app.store.rows import TrialRow
from app.store.series import load_series
from app.study.protocol import visible_variant


def trial_meta(tr: TrialRow, blinded: bool) -> dict[str, Any]:
    """What the trial's row adds to the file: its counter, state, metrics and ratings."""
    return {"trial_id": tr.id, "participant_code": tr.participant_code,
            "trial": f"{tr.k} of {tr.n}", "variant_code": tr.variant_code,
            "variant": visible_variant(tr.variant, blinded), "state": tr.state.value,
            "end_reason": None if tr.end_reason is None else tr.end_reason.value,
            "metrics": tr.metrics, "ratings": tr.ratings, "simulated": tr.simulated}


def trial_mcap(store: Store, tid: int, blinded: bool) -> bytes | None:
    """The trial's MCAP, or None when it has no series file (KeyError/404 for no such trial)."""
    from robot_link.bags.mcap_export import write_trial_mcap

    tr = store.trial(tid)
    if not tr.series_path:
        return None
    series = load_series(store.data_dir / tr.series_path)
    if blinded:
        series["meta"] = {**series["meta"], "variant": None, "params": None}
    buf = io.BytesIO()
    write_trial_mcap(buf, series, float(tr.started_at or 0.0), trial_meta(tr, blinded))
    return buf.getvalue()
