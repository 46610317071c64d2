"""The sweep's TOML spec: parsed, checked and normalised before anything runs.

A sweep is a design over the things that decide a simulated campaign: any ``Params``
field (for every variant or for one, ``"PTSFM.t_cr"``), the base limits (which are
``Params`` fields too), the simulated pedestrian (its model, its ``PedModel``
constants ``ped.*`` and the centres of its trait distributions ``traits.*``), the
scenario and the campaign seeds.  Every mistake a spec can hold (an unknown key or
field, an empty range, a wrong type, a value a dataclass refuses) is a ``SpecError``
naming the dotted key, raised here, so that a bad spec fails before the first trial.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, fields
from enum import StrEnum
from pathlib import Path
from typing import Any

from nav_core.params import Params, Variant
from nav_core.ped_traits import TRAIT_RANGES, trait_centre
from nav_core.pedestrian import PedModel
from nav_core.scenarios import SCENARIOS


class SpecError(ValueError):
    """A spec problem; the message starts with the dotted key at fault."""


class DesignKind(StrEnum):
    """How the unit hypercube is filled: full factorial, i.i.d. uniform, Saltelli's
    Sobol' scheme (variance-based indices), Latin hypercube."""

    GRID = "grid"
    RANDOM = "random"
    SOBOL = "sobol"
    LHS = "lhs"


class Pedestrian(StrEnum):
    """The simulated pedestrian: pedsafe's anticipating walker, a plain Helbing walker
    (no anticipation), or one that ignores the robot altogether (no anticipation, no
    short-range robot repulsion)."""

    ANTICIPATING = "anticipating"
    HELBING = "helbing"
    OBLIVIOUS = "oblivious"

    def model(self, **changes: Any) -> PedModel:
        bases: dict[Pedestrian, dict[str, Any]] = {
            Pedestrian.ANTICIPATING: {}, Pedestrian.HELBING: {"anticipation": False},
            Pedestrian.OBLIVIOUS: {"anticipation": False, "a_robot": 0.0}}
        base = bases[self]
        return PedModel(**{**base, **changes})


VARIANTS = tuple(v.value for v in Variant)
PARAM_FIELDS = {f.name: f for f in fields(Params)}
PED_FIELDS = {f.name: f for f in fields(PedModel)}
TRAITS = tuple(k for k in TRAIT_RANGES if k != "side") + ("p_right",)
SWEEP_KEYS = {"design", "points", "levels", "seed", "seeds", "participants", "repeats",
              "variants", "scenario", "pedestrian", "batch", "chunk", "navigators", "sensing", "base"}


@dataclass(frozen=True)
class Dimension:
    """One axis of the design: ``key`` (dotted, as in the spec), either a numeric
    ``low``..``high`` range (``log``: uniform in log space; ``integer``: rounded) or a
    tuple of discrete ``values``."""

    key: str
    low: float | None = None
    high: float | None = None
    log: bool = False
    integer: bool = False
    values: tuple = ()

    @property
    def numeric(self) -> bool:
        return self.low is not None or all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                           for v in self.values)

    def at(self, u: float) -> Any:
        """The dimension's value at the unit coordinate ``u`` in [0, 1)."""
        if self.values:
            return self.values[min(int(u * len(self.values)), len(self.values) - 1)]
        assert self.low is not None and self.high is not None
        if self.log:
            value = math.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low)))
        else:
            value = self.low + u * (self.high - self.low)
        return round(value) if self.integer else float(value)

    def levels(self, n: int) -> tuple:
        """``n`` evenly spaced levels for a grid (the discrete values as they are)."""
        if self.values:
            return self.values
        if n == 1:
            return (self.at(0.5),)
        return tuple(dict.fromkeys(self.at(i / (n - 1)) if i < n - 1 else self._top()
                                   for i in range(n)))

    def _top(self) -> Any:
        assert self.high is not None
        return int(self.high) if self.integer else float(self.high)


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep (see docs/sweeps.md for the TOML format)."""

    design: DesignKind = DesignKind.SOBOL
    points: int = 8
    levels: int = 3
    seed: int = 0
    seeds: tuple[int, ...] = (0,)
    participants: int = 6
    repeats: int = 3
    variants: tuple[str, ...] = VARIANTS
    scenario: str = "facing"
    pedestrian: Pedestrian = Pedestrian.ANTICIPATING
    batch: int = 50
    chunk: int = 1
    params: tuple[tuple[str, Any], ...] = ()            # fixed overrides, every variant
    variant_params: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = ()
    dimensions: tuple[Dimension, ...] = ()
    # Researchers' own navigators (nav_core.navigators): variant name -> "package.module:Name".
    navigators: tuple[tuple[str, str], ...] = ()
    sensing: str = "ideal"  # nav_core.sensing.SimModel.named: "ideal" | "perception"
    base: str = "ideal"  # "ideal" | "scout"

    @property
    def trials_per_run(self) -> int:
        return self.participants * self.repeats * len(self.variants)

    def canonical(self) -> str:
        """A stable JSON text of the spec: equal specs, equal text (the manifest's key)."""
        return json.dumps(dataclasses.asdict(self), sort_keys=True, default=str)

    def digest(self) -> str:
        return hashlib.sha256(self.canonical().encode()).hexdigest()[:16]


def load_spec(path: Path) -> SweepSpec:
    """Read and check a spec file; SpecError (a ValueError) naming the key."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML ({exc})") from None
    return parse_spec(data)


def parse_spec(data: Mapping[str, Any]) -> SweepSpec:
    """Check a parsed spec document and build the ``SweepSpec``."""
    unknown = sorted(set(data) - {"sweep", "params", "dimensions"})
    if unknown:
        raise SpecError(f"{unknown[0]}: unknown table (expected sweep, params, dimensions)")
    sweep = _table(data, "sweep")
    bad = sorted(set(sweep) - SWEEP_KEYS)
    if bad:
        raise SpecError(f"sweep.{bad[0]}: unknown key (expected one of {sorted(SWEEP_KEYS)})")
    kw: dict[str, Any] = {}
    if "design" in sweep:
        kw["design"] = _enum(DesignKind, sweep["design"], "sweep.design")
    if "pedestrian" in sweep:
        kw["pedestrian"] = _enum(Pedestrian, sweep["pedestrian"], "sweep.pedestrian")
    for key in ("points", "levels", "participants", "repeats", "batch", "chunk"):
        if key in sweep:
            kw[key] = _int(sweep[key], f"sweep.{key}", 1)
    if "seed" in sweep:
        kw["seed"] = _int(sweep["seed"], "sweep.seed", 0)
    if "seeds" in sweep:
        seeds = _list(sweep["seeds"], "sweep.seeds")
        kw["seeds"] = tuple(_int(s, f"sweep.seeds.{i}", 0) for i, s in enumerate(seeds))
        if len(set(kw["seeds"])) != len(kw["seeds"]):
            raise SpecError("sweep.seeds: duplicates are not allowed")
    own = _navigators(sweep["navigators"]) if "navigators" in sweep else ()
    if own:
        kw["navigators"] = own
        kw["variants"] = VARIANTS + tuple(name for name, _ in own)
    known = VARIANTS + tuple(name for name, _ in own)
    if "variants" in sweep:
        names = _list(sweep["variants"], "sweep.variants")
        for i, v in enumerate(names):
            if v not in known:
                raise SpecError(f"sweep.variants.{i}: unknown variant {v!r} (one of {known}; "
                                "your own navigators go in sweep.navigators)")
        if len(set(names)) != len(names):
            raise SpecError("sweep.variants: duplicates are not allowed")
        kw["variants"] = tuple(v for v in known if v in names)  # the paper's order, then the spec's
    for key in ("sensing", "base"):
        if key in sweep:
            kw[key] = sweep[key]
    if "sensing" in kw or "base" in kw:
        from nav_core.sensing import SimModel

        try:
            SimModel.named(kw.get("sensing", "ideal"), kw.get("base", "ideal"))
        except (ValueError, TypeError) as exc:
            key = "base" if str(exc).startswith("base") else "sensing"
            raise SpecError(f"sweep.{key}: {exc}") from None
    if "scenario" in sweep:
        kw["scenario"] = _scenario(sweep["scenario"], "sweep.scenario")
    spec = SweepSpec(**kw)
    if spec.design is DesignKind.SOBOL and spec.points & (spec.points - 1):
        raise SpecError(f"sweep.points: the sobol design needs a power of 2, got {spec.points}")

    common, per_variant = _params(_table(data, "params"))
    dims = tuple(_dimension(f"dimensions.{key}", key, value)
                 for key, value in _table(data, "dimensions").items())
    spec = dataclasses.replace(spec, params=common, variant_params=per_variant, dimensions=dims)
    for dim in dims:  # the spec's extremes must build, so no design point fails mid-sweep
        for value in (dim.values or (dim.at(0.0), dim._top())):
            try:
                resolve(spec, {dim.key: value})
            except (ValueError, TypeError) as exc:
                raise SpecError(f"dimensions.{dim.key}: {value!r} is refused ({exc})") from None
    try:
        resolve(spec, {})
    except (ValueError, TypeError) as exc:
        raise SpecError(f"params: {exc}") from None
    return spec


def _navigators(value: Any) -> tuple[tuple[str, str], ...]:
    """``sweep.navigators``: a table of variant name -> "package.module:Name", each loaded
    here once, so a navigator that does not import fails before the first trial."""
    import re

    from nav_core.navigators import load_navigator

    if not isinstance(value, Mapping):
        raise SpecError("sweep.navigators: expected a table of NAME = \"package.module:Name\"")
    out = []
    for name, spec in value.items():
        where = f"sweep.navigators.{name}"
        if name in VARIANTS or not re.fullmatch(r"[A-Za-z][A-Za-z0-9_-]{0,15}", name):
            raise SpecError(f"{where}: the name must be 1-16 letters, digits, _ or - and not one of {VARIANTS}")
        try:
            load_navigator(spec)
        except ValueError as exc:
            raise SpecError(f"{where}: {exc}") from None
        out.append((name, spec))
    return tuple(out)


def with_navigators(spec: SweepSpec, specs: list[str]) -> SweepSpec:
    """``spec`` with ``--navigator package.module:Name`` variants added, each named by its
    navigator (``nav_core.navigators.navigator_name``); SpecError naming the flag."""
    from nav_core.navigators import load_navigator, navigator_name

    table = dict(spec.navigators)
    for text in specs:
        try:
            name = navigator_name(load_navigator(text))
        except ValueError as exc:
            raise SpecError(f"--navigator: {exc}") from None
        if name in table or name in VARIANTS:
            raise SpecError(f"--navigator {text}: the variant name {name!r} is taken")
        table[name] = text
    own = _navigators(table)
    names = tuple(n for n, _ in own if n not in spec.variants)
    return dataclasses.replace(spec, navigators=own, variants=spec.variants + names)


@dataclass(frozen=True)
class RunConfig:
    """Everything one design point decides: ``params`` per variant, the pedestrian's
    ``model`` and trait ``centre`` / ``p_right``, the ``scenario``."""

    params: tuple[tuple[str, Params], ...]
    model: PedModel
    centre: tuple[tuple[str, float], ...]
    p_right: float
    scenario: str
    pedestrian: Pedestrian

    def params_of(self, variant: str) -> Params:
        return dict(self.params)[variant]


def resolve(spec: SweepSpec, values: Mapping[str, Any]) -> RunConfig:
    """The configuration at one design point (``values``: dimension key → value)."""
    common = dict(spec.params)
    per_variant = {v: dict(p) for v, p in spec.variant_params}
    ped_changes: dict[str, Any] = {}
    centre: dict[str, float] = {}
    p_right = None
    scenario, pedestrian = spec.scenario, spec.pedestrian
    for key, value in values.items():
        head, _, tail = key.partition(".")
        if key == "scenario":
            scenario = value
        elif key == "pedestrian":
            pedestrian = Pedestrian(value)
        elif head == "ped":
            ped_changes[tail] = value
        elif head == "traits":
            if tail == "p_right":
                p_right = float(value)
            else:
                centre[tail] = float(value)
        elif head in spec.variants:
            per_variant.setdefault(head, {})[tail] = value
        else:
            common[key] = value
    params = tuple((v, Params.from_mapping({**common, **per_variant.get(v, {})}))
                   for v in spec.variants)
    for name, c in centre.items():
        lo = TRAIT_RANGES[name][0]
        if c - trait_centre(name) + lo <= 0:
            raise ValueError(f"traits.{name}: centre {c} puts the range below 0")
    if p_right is not None and not 0.0 <= p_right <= 1.0:
        raise ValueError(f"traits.p_right: must lie in [0, 1], got {p_right}")
    from nav_core.ped_traits import P_RIGHT

    return RunConfig(params=params, model=pedestrian.model(**ped_changes),
                     centre=tuple(sorted(centre.items())),
                     p_right=P_RIGHT if p_right is None else p_right, scenario=scenario,
                     pedestrian=pedestrian)


# -- parsing helpers ------------------------------------------------------------------------

def _table(data: Mapping[str, Any], key: str) -> Mapping[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, Mapping):
        raise SpecError(f"{key}: expected a table, got {type(value).__name__}")
    return value


def _list(value: Any, key: str) -> list:
    if not isinstance(value, list) or not value:
        raise SpecError(f"{key}: expected a non-empty list, got {value!r}")
    return value


def _int(value: Any, key: str, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise SpecError(f"{key}: expected an integer >= {lo}, got {value!r}")
    return value


def _enum(kind, value: Any, key: str):
    try:
        return kind(value)
    except ValueError:
        raise SpecError(f"{key}: unknown value {value!r} (one of {[k.value for k in kind]})") \
            from None


def _scenario(value: Any, key: str) -> str:
    if value not in SCENARIOS:
        raise SpecError(f"{key}: unknown scenario {value!r} (one of {SCENARIOS})")
    return value


def _field_type(key: str, tail: str) -> tuple[str, Any]:
    """(kind, dataclass field) of a dimension or params key; SpecError if unknown."""
    head, dot, rest = tail.partition(".")
    if tail in ("scenario", "pedestrian"):
        return tail, None
    if head == "ped" and dot:
        if rest not in PED_FIELDS:
            raise SpecError(f"{key}: unknown PedModel field {rest!r}")
        return "ped", PED_FIELDS[rest]
    if head == "traits" and dot:
        if rest not in TRAITS:
            raise SpecError(f"{key}: unknown trait {rest!r} (one of {TRAITS})")
        return "trait", None
    name = rest if head in VARIANTS and dot else tail
    if name not in PARAM_FIELDS:
        raise SpecError(f"{key}: unknown field {name!r} (a Params field, VARIANT.field, "
                        "ped.field, traits.name, pedestrian or scenario)")
    return "param", PARAM_FIELDS[name]


def _params(table: Mapping[str, Any]):
    common: dict[str, Any] = {}
    per_variant: dict[str, dict[str, Any]] = {}
    for key, value in table.items():
        if key in VARIANTS and isinstance(value, Mapping):
            for name, v in value.items():
                _field_type(f"params.{key}.{name}", name)
                per_variant.setdefault(key, {})[name] = v
        else:
            _field_type(f"params.{key}", key)
            common[key] = value
    for label, values in [("params", common)] + [(f"params.{v}", p) for v, p in per_variant.items()]:
        try:
            Params.from_mapping(values)
        except (ValueError, TypeError) as exc:
            raise SpecError(f"{label}.{exc!s}" if ":" in str(exc) else f"{label}: {exc}") \
                from None
    return (tuple(sorted(common.items())),
            tuple(sorted((v, tuple(sorted(p.items()))) for v, p in per_variant.items())))


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _dimension(key: str, name: str, value: Any) -> Dimension:
    kind, field = _field_type(key, name)
    if not isinstance(value, Mapping):
        raise SpecError(f"{key}: expected a table such as {{ range = [lo, hi] }} or "
                        f"{{ values = [...] }}, got {value!r}")
    extra = sorted(set(value) - {"range", "values", "log"})
    if extra:
        raise SpecError(f"{key}.{extra[0]}: unknown key (expected range, values, log)")
    if ("range" in value) == ("values" in value):
        raise SpecError(f"{key}: give exactly one of range or values")
    log = value.get("log", False)
    if not isinstance(log, bool):
        raise SpecError(f"{key}.log: expected true or false, got {log!r}")
    ftype = None if field is None else str(field.type)
    if "values" in value:
        values = _list(value["values"], f"{key}.values")
        for i, v in enumerate(values):
            if kind == "scenario":
                _scenario(v, f"{key}.values.{i}")
            elif kind == "pedestrian":
                _enum(Pedestrian, v, f"{key}.values.{i}")
            elif ftype in ("float", "int") and not _number(v):
                raise SpecError(f"{key}.values.{i}: expected a number, got {v!r}")
            elif ftype == "bool" and not isinstance(v, bool):
                raise SpecError(f"{key}.values.{i}: expected true or false, got {v!r}")
            elif ftype == "str" and not isinstance(v, str):
                raise SpecError(f"{key}.values.{i}: expected a string, got {v!r}")
            elif kind == "trait" and not _number(v):
                raise SpecError(f"{key}.values.{i}: expected a number, got {v!r}")
        if len(set(map(repr, values))) != len(values):
            raise SpecError(f"{key}.values: duplicates are not allowed")
        if log:
            raise SpecError(f"{key}.log: only a range can be log-spaced")
        return Dimension(name, values=tuple(values))
    if kind in ("scenario", "pedestrian") or ftype in ("str", "bool"):
        raise SpecError(f"{key}.range: {name} takes values = [...], not a range")
    rng = value["range"]
    if not (isinstance(rng, list) and len(rng) == 2 and all(_number(v) for v in rng)):
        raise SpecError(f"{key}.range: expected [low, high] numbers, got {rng!r}")
    low, high = float(rng[0]), float(rng[1])
    if not low < high:
        raise SpecError(f"{key}.range: empty range [{rng[0]}, {rng[1]}] (low must be < high)")
    if log and low <= 0:
        raise SpecError(f"{key}.range: a log range needs low > 0, got {rng[0]}")
    integer = ftype == "int"
    if integer and not (float(low).is_integer() and float(high).is_integer()):
        raise SpecError(f"{key}.range: {name} is an integer; expected integer bounds, got {rng!r}")
    return Dimension(name, low=low, high=high, log=log, integer=integer)
