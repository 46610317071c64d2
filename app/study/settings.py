"""Study settings: defaults (the paper's design and Table I), validation, JSON encoding.

Settings are one JSON document in the study row: ``variants`` (default the four),
``repeats`` per variant (5), ``params`` per variant (Table I, T_h = 0 for SFM/TSFM),
``blinded`` (True), ``scenario`` ("facing"), ``timeout_s`` (60 s of trial time),
``goal_radius`` (0.5 m) and ``navigators`` (``{name: "package.module:Name"}``, default none):
researchers' own navigators (nav_core.navigators), each usable in ``variants`` by its name
as one more variant, blinded and scored like the paper's four. A custom navigator takes no
``params`` (it carries its own). Errors are InvalidInput naming the field (HTTP 422).
"""

from __future__ import annotations

import math
import re
from typing import Any

from app.common.finite import json_safe
from app.study.protocol import InvalidInput
from nav_core.params import Params, Variant, params_for

DEFAULT_VARIANTS = ("SFM", "TSFM", "PSFM", "PTSFM")
# A custom navigator's name: stored in the trial's 16-character variant column.
NAVIGATOR_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,15}$")


def encode_numbers(d: dict[str, Any] | None) -> dict[str, Any] | None:
    """Non-finite floats as strings ("inf", "-inf", "nan"): strict JSON (PostgreSQL) has none."""
    if d is None:
        return None
    return {k: (repr(float(v)) if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in d.items()}


def decode_numbers(d: dict[str, Any] | None) -> dict[str, Any] | None:
    if d is None:
        return None
    return {k: (float(v) if v in ("inf", "-inf", "nan") else v) for k, v in d.items()}


def params_json(p: Params) -> dict[str, Any]:
    """Params as JSON-safe dict (an infinite force_cap becomes None = off)."""
    return json_safe(p.as_dict())


def default_settings(variants=DEFAULT_VARIANTS) -> dict[str, Any]:
    return {
        "variants": list(variants),
        "repeats": 5,
        "params": {v: params_json(params_for(Variant(v))) for v in variants},
        "blinded": True,
        "scenario": "facing",
        "timeout_s": 60.0,
        "goal_radius": 0.5,
        "navigators": {},
    }


def validate_navigators(navigators: Any) -> dict[str, str]:
    """``{name: spec}``: names as ``NAVIGATOR_NAME``, none of the paper's four, and each spec
    loads as a Navigator (nav_core.navigators.load_navigator: only modules already on the
    server's Python path can be named)."""
    from nav_core.navigators import load_navigator

    if not isinstance(navigators, dict):
        raise InvalidInput("navigators: expected an object {name: 'package.module:Name'}")
    for name, spec in navigators.items():
        if not isinstance(name, str) or not NAVIGATOR_NAME.match(name) or name in DEFAULT_VARIANTS:
            raise InvalidInput(f"navigators.{name}: a name of 1-16 letters, digits, _ or -, starting with a letter, "
                             f"and not one of {', '.join(DEFAULT_VARIANTS)}")
        try:
            load_navigator(spec)
        except ValueError as exc:
            raise InvalidInput(f"navigators.{name}: {str(exc).removeprefix('navigator: ')}") from None
    return dict(navigators)


def is_custom(settings: dict[str, Any], variant: str) -> bool:
    """Whether ``variant`` is one of the study's own navigators rather than the paper's."""
    return variant in (settings.get("navigators") or {})


def validate_settings(settings: dict[str, Any]) -> dict[str, Any]:
    """Check and normalise study settings; InvalidInput names the offending field."""
    out = dict(settings)
    out["navigators"] = navigators = validate_navigators(out.get("navigators") or {})
    variants = out.get("variants")
    if not isinstance(variants, list) or not variants:
        raise InvalidInput("variants: expected a non-empty list")
    for i, v in enumerate(variants):
        if v not in DEFAULT_VARIANTS and v not in navigators:
            known = ", ".join([x.value for x in Variant] + list(navigators))
            raise InvalidInput(f"variants.{i}: unknown variant {v!r} (one of {known}; "
                               "a navigator of your own is named in navigators first)")
    if len(set(variants)) != len(variants):
        raise InvalidInput("variants: duplicates are not allowed")
    from nav_core.scenarios import SCENARIOS

    if out.get("scenario") not in SCENARIOS:
        raise InvalidInput(f"scenario: unknown scenario {out.get('scenario')!r} (one of {', '.join(SCENARIOS)})")
    params = dict(out.get("params") or {})
    normalised = {}
    for v in variants:
        if v in navigators:
            if params.get(v):
                raise InvalidInput(f"params.{v}: a navigator of your own takes no parameters here")
            continue
        given = params.get(v)
        try:
            # params_for: T_h is 0 for the plain variants, as Table I prints it.
            p = params_for(Variant(v), None if given is None else Params.from_mapping(given))
        except (ValueError, TypeError) as exc:
            msg = str(exc)
            sep = ": " if msg.startswith("unknown") else "."
            raise InvalidInput(f"params.{v}{sep}{msg}") from None
        normalised[v] = params_json(p)
    extra = sorted(set(params) - set(variants))
    if extra:
        raise InvalidInput(f"params.{extra[0]}: not one of the study's variants")
    out["params"] = normalised
    return out
