"""Per-participant traits of the simulated pedestrian (see nav_core.pedestrian).

A participant is one frozen ``PedestrianTraits``; the model steps a crowd from the
struct-of-arrays ``TraitArrays``.  ``draw_traits`` samples from the documented
``TRAIT_RANGES``: desired speed v0 ~ N(1.30, 0.12) clipped to [1.1, 1.5] m/s;
relaxation time τ ~ U(0.4, 0.6) s; reaction range ~ U(8, 14) m; reaction time
(look-ahead horizon) ~ U(3, 5) s; comfortable clearance (centre to centre) ~
U(0.9, 1.3) m; keeps right with probability ``P_RIGHT`` = 0.75, else left.

Updates merge: ``PedestrianTraits.replace``, ``TraitArrays.replace`` and ``merge_traits``
change the traits named and keep every other one (drawn or given), so setting one trait
never resets the rest to defaults. ``check_overrides`` validates such a partial mapping
(e.g. the ``[traits]`` table of ``--ped-params``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

#: Documented ranges [lo, hi] of each drawn trait (``side`` is -1 right / +1 left).
TRAIT_RANGES: dict[str, tuple[float, float]] = {
    "desired_speed": (1.1, 1.5),
    "relaxation_time": (0.4, 0.6),
    "reaction_range": (8.0, 14.0),
    "reaction_time": (3.0, 5.0),
    "clearance": (0.9, 1.3),
    "side": (-1.0, 1.0),
}
P_RIGHT = 0.75  # share of right-keeping participants


@dataclass(frozen=True)
class PedestrianTraits:
    """One participant: ``desired_speed`` v0 [m/s], ``relaxation_time`` τ [s],
    ``reaction_range`` [m], ``reaction_time`` look-ahead horizon [s], ``clearance``
    comfortable centre-to-centre passing distance [m], ``side`` -1 = keeps right,
    +1 = keeps left."""

    desired_speed: float = 1.3
    relaxation_time: float = 0.5
    reaction_range: float = 11.0
    reaction_time: float = 4.0
    clearance: float = 1.1
    side: int = -1

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "side":
                if value not in (-1, 1) or isinstance(value, bool):
                    raise ValueError(f"side: must be -1 (right) or +1 (left), got {value!r}")
                object.__setattr__(self, "side", int(value))
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) \
                    or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{f.name}: must be a finite number > 0, got {value!r}")
            object.__setattr__(self, f.name, float(value))

    def replace(self, **changes) -> PedestrianTraits:
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True, eq=False)
class TraitArrays:
    """Struct of arrays: the fields of ``PedestrianTraits``, each of shape (N,)."""

    desired_speed: np.ndarray
    relaxation_time: np.ndarray
    reaction_range: np.ndarray
    reaction_time: np.ndarray
    clearance: np.ndarray
    side: np.ndarray

    def __len__(self) -> int:
        return len(self.desired_speed)

    def replace(self, **changes) -> TraitArrays:
        """The named traits changed (a scalar applies to every pedestrian), the rest kept."""
        n = len(self)
        return dataclasses.replace(self, **{k: np.broadcast_to(np.asarray(v, float), (n,)).copy()
                                            for k, v in changes.items()})

    def row(self, i: int) -> PedestrianTraits:
        return PedestrianTraits(**{f.name: (int(getattr(self, f.name)[i]) if f.name == "side"
                                            else float(getattr(self, f.name)[i]))
                                   for f in fields(self)})


_NAMES = tuple(f.name for f in fields(PedestrianTraits))


def stack_traits(traits, n: int) -> TraitArrays:
    """Broadcast ``traits`` to N pedestrians.

    ``traits``: one ``PedestrianTraits`` (applies to all), a sequence of N of them, or
    a ``TraitArrays`` of length N.  Raises ValueError on a length mismatch.
    """
    if isinstance(traits, TraitArrays):
        if len(traits) != n:
            raise ValueError(f"traits: expected {n} pedestrians, got {len(traits)}")
        return traits
    if isinstance(traits, PedestrianTraits):
        traits = [traits] * n
    traits = list(traits)
    if len(traits) != n:
        raise ValueError(f"traits: expected {n} pedestrians, got {len(traits)}")
    if not all(isinstance(t, PedestrianTraits) for t in traits):
        raise ValueError("traits: expected PedestrianTraits items")
    return TraitArrays(**{k: np.array([getattr(t, k) for t in traits], float).reshape(n)
                          for k in _NAMES})


def check_overrides(overrides: Mapping[str, Any]) -> dict[str, float | int]:
    """A partial mapping of trait values, checked as ``PedestrianTraits`` checks them;
    ValueError naming an unknown or invalid trait."""
    if not isinstance(overrides, Mapping):
        raise ValueError(f"traits: expected a mapping of trait values, got {type(overrides).__name__}")
    unknown = sorted(set(overrides) - set(_NAMES))
    if unknown:
        raise ValueError(f"unknown trait(s): {', '.join(unknown)} (known: {', '.join(_NAMES)})")
    checked = PedestrianTraits().replace(**overrides)  # raises naming the field
    return {k: getattr(checked, k) for k in overrides}


def merge_traits(traits, overrides: Mapping[str, Any], n: int) -> TraitArrays:
    """``traits`` (as ``stack_traits`` takes them) for N pedestrians with ``overrides`` set
    on every one of them; the traits not named keep their values."""
    return stack_traits(traits, n).replace(**check_overrides(overrides))


def trait_centre(name: str) -> float:
    """The centre [unit of the trait] of ``name``'s documented distribution."""
    if name not in TRAIT_RANGES or name == "side":
        raise ValueError(f"trait: unknown trait {name!r}; expected one of "
                         f"{[k for k in TRAIT_RANGES if k != 'side']}")
    lo, hi = TRAIT_RANGES[name]
    return 1.30 if name == "desired_speed" else 0.5 * (lo + hi)


def draw_traits(rng: np.random.Generator, n: int | None = None,
                centre: Mapping[str, float] | None = None, p_right: float = P_RIGHT):
    """Draw one participant's traits (or a list of ``n``) from ``rng``; see ``TRAIT_RANGES``.

    ``centre`` moves a trait's distribution (same shape and width) to a new centre, e.g.
    ``{"desired_speed": 1.1}`` draws v0 ~ N(1.10, 0.12) clipped to [0.9, 1.3] m/s;
    ``p_right`` is the share keeping right.  The defaults draw exactly as before, and
    the draws happen in the same order whatever the arguments (a sweep over a centre
    keeps every participant's random numbers).
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng: expected a numpy Generator, got {type(rng).__name__}")
    shift = {name: float(value) - trait_centre(name) for name, value in (centre or {}).items()}
    if not 0.0 <= p_right <= 1.0:
        raise ValueError(f"p_right: must lie in [0, 1], got {p_right!r}")
    if n is not None:
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"n: must be an integer >= 0, got {n!r}")
        return [draw_traits(rng, None, centre, p_right) for _ in range(int(n))]
    lo, hi = TRAIT_RANGES["desired_speed"]
    ds = shift.get("desired_speed", 0.0)
    speed = float(np.clip(rng.normal(1.30 + ds, 0.12), lo + ds, hi + ds))

    def uniform(name: str) -> float:
        lo, hi = TRAIT_RANGES[name]
        return float(rng.uniform(lo, hi)) + shift.get(name, 0.0)

    return PedestrianTraits(
        desired_speed=speed,
        relaxation_time=uniform("relaxation_time"),
        reaction_range=uniform("reaction_range"),
        reaction_time=uniform("reaction_time"),
        clearance=uniform("clearance"),
        side=-1 if rng.random() < p_right else 1,
    )
