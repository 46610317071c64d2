"""What arming a trial hands the control loop: its navigator, parameters and labels.

The Lab checks that a trial may be armed (app/lab/service.py); this module turns the trial's
record and the study's settings into the loop's ``TrialPlan``: the paper's navigator of the
trial's variant with the study's parameters (Table I unless changed), or a study's own
navigator loaded afresh, and the labels the view and recordings show (only the letter code
while the study is blinded).
"""

from __future__ import annotations

from typing import Any

from app.control.ticks import TrialInfo
from app.control.trial_run import TrialPlan
from app.store.rows import TrialRow
from app.study.protocol import ProtocolError, visible_variant
from nav_core.navigators import PAPER_VARIANTS, Navigator, SocialForce, load_navigator
from nav_core.params import Params, Variant


def trial_navigator(settings: dict[str, Any], variant: str, params: Params) -> Navigator:
    """What a trial of ``variant`` steps: the paper's navigator with ``params``, or the study's
    own (settings ``navigators``; ProtocolError if it no longer loads, so the arm fails)."""
    if variant in PAPER_VARIANTS:
        return SocialForce(Variant(variant), params)
    spec = (settings.get("navigators") or {}).get(variant)
    if spec is None:
        raise ProtocolError(f"variant {variant}: neither the paper's nor one of the study's navigators")
    try:
        return load_navigator(spec)
    except ValueError as exc:
        raise ProtocolError(f"variant {variant}: {exc}") from None


def trial_plan(tr: TrialRow, settings: dict[str, Any], simulated: bool) -> TrialPlan:
    """The loop's plan for trial ``tr`` under the study's ``settings``. ``plan.info.params``
    is what is stored with the trial (JSON; empty for a study's own navigator, which
    carries its own)."""
    params_json = settings["params"].get(tr.variant, {})
    params = Params.from_mapping(params_json)
    navigator = trial_navigator(settings, tr.variant, params)
    info = TrialInfo(trial_id=tr.id, participant_code=tr.participant_code, label=tr.label,
                     variant_code=tr.variant_code, variant=visible_variant(tr.variant, settings["blinded"]),
                     params=params_json, simulated=simulated)
    return TrialPlan(trial_id=tr.id, info=info, variant=tr.variant, params=params,
                     timeout_s=float(settings["timeout_s"]), goal_radius=float(settings["goal_radius"]),
                     navigator=navigator)
