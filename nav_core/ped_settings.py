"""The simulated pedestrians as one value: the shared model constants plus trait overrides.

Why it exists: ``--ped-params FILE`` (``pedsafe sim``, ``campaign``) changes the pedestrian
model as ``--params`` changes the navigator's, and both halves must merge rather than
replace: a file that sets ``noise`` keeps every other ``PedModel`` constant, and one that
sets ``desired_speed`` keeps each participant's other traits as drawn from the seed. The
mapping (parsed TOML) has two optional tables::

    [model]    # PedModel constants shared by every pedestrian (nav_core.pedestrian)
    noise = 0.02
    [traits]   # set on every participant; the traits not named stay drawn
    desired_speed = 1.2
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from nav_core.ped_traits import check_overrides
from nav_core.pedestrian import DEFAULT_MODEL, PedModel

_TABLES = ("model", "traits")


@dataclass(frozen=True)
class PedSettings:
    """``model`` the constants of every pedestrian; ``traits`` trait values set on every
    participant (the others drawn); an empty ``traits`` changes no draw."""

    model: PedModel = DEFAULT_MODEL
    traits: Mapping[str, float | int] = field(default_factory=dict)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> PedSettings:
        """From ``{"model": {...}, "traits": {...}}`` (both optional), merged onto the
        defaults; ValueError naming the table and the key (``model.noise: ...``)."""
        unknown = sorted(set(values) - set(_TABLES))
        if unknown:
            raise ValueError(f"unknown table(s): {', '.join(unknown)} (expected [model] and/or [traits])")
        model, traits = values.get("model", {}), values.get("traits", {})
        for name, table in (("model", model), ("traits", traits)):
            if not isinstance(table, Mapping):
                raise ValueError(f"{name}: expected a table, got {table!r}")
        try:
            merged = PedModel.from_mapping(model)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"model.{exc}" if not str(exc).startswith("unknown") else f"model: {exc}") from None
        try:
            checked = check_overrides(traits)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"traits.{exc}" if not str(exc).startswith("unknown") else f"traits: {exc}") from None
        return cls(model=merged, traits=checked)

    def trial_traits(self, traits=None):
        """What ``run_trial``'s ``traits`` takes: None or the mapping of overrides when no
        ``traits`` are given, else ``traits`` with the overrides set on them."""
        if not self.traits:
            return traits
        if traits is None:
            return dict(self.traits)
        return traits.replace(**self.traits)

    def to_toml(self) -> str:
        """A TOML document that ``from_mapping`` reads back (every model constant, the
        overrides set)."""
        lines = ["# pedsafe pedestrian model (SI units; nav_core.pedestrian)", "[model]"]
        for f in fields(self.model):
            value = getattr(self.model, f.name)
            text = ("true" if value else "false") if isinstance(value, bool) else (
                "inf" if isinstance(value, float) and math.isinf(value) else repr(value))
            lines.append(f"{f.name} = {text}")
        lines += ["", "# traits set on every participant (those not named are drawn per participant)",
                  "[traits]"]
        lines += [f"{k} = {v!r}" for k, v in self.traits.items()]
        return "\n".join(lines) + "\n"
