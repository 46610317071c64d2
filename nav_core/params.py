"""Navigator parameters: the one home of every tunable constant.

Defaults equal the paper's Table I (SFM/PSFM and TSFM/PTSFM share one table; the
variant decides which constants are read). Limits follow the Agilex Scout Mini.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any


# str + Enum, not StrEnum: f"{variant}" reads "Variant.SFM" today and callers rely on .value.
class Variant(str, enum.Enum):  # noqa: UP042
    """The four navigators of the paper (§III)."""

    SFM = "SFM"  # distance-based social force, eq. (10)
    TSFM = "TSFM"  # PTTC-based social force, eq. (11)
    PSFM = "PSFM"  # SFM averaged over the prediction horizon, eq. (13)
    PTSFM = "PTSFM"  # TSFM averaged over the prediction horizon, eq. (13)

    @property
    def uses_pttc(self) -> bool:
        return self in (Variant.TSFM, Variant.PTSFM)

    @property
    def predictive(self) -> bool:
        return self in (Variant.PSFM, Variant.PTSFM)


WEIGHTINGS = ("uniform", "decay")


@dataclass(frozen=True)
class Params:
    """Navigator constants in SI units (paper Table I unless noted).

    Robot dynamics, eq. (4): ``mass`` m [kg], ``inertia`` I [kg m^2],
    ``torque_arm`` b [m].  Desired force, eq. (6): ``tau_d`` [s].
    SFM, eq. (10): ``alpha`` [N], ``beta`` [m].  Speed law, eq. (7): ``sigma`` [N],
    ``v_max`` [m/s].  TSFM, eq. (11): ``t_cr`` (T_cr) [s], ``beta_t`` (β_T) [s].
    Prediction, eq. (13)/(14): ``t_h`` (T_h) [s], used only by PSFM/PTSFM; Table I
    lists 0 for the plain variants and 2.0 s for the predictive ones.
    Boundary, eq. (9): ``alpha_b`` [N], ``beta_b`` [m].

    Not in the paper: the base's saturation limits (Scout Mini: 3.0 m/s,
    2.52 rad/s; ``v_min`` = 0 forbids blind reversing), acceleration limits the
    base's own controller enforces, the prediction weighting, the quadrature size
    per panel, and an optional cap on |f_soc| (off by default).
    """

    mass: float = 20.0
    inertia: float = 1.0
    torque_arm: float = 0.5
    tau_d: float = 0.3
    alpha: float = 183.5
    beta: float = 1.9
    sigma: float = 140.0
    t_cr: float = 2.5
    beta_t: float = 0.2
    t_h: float = 2.0
    alpha_b: float = 300.0
    beta_b: float = 0.5
    v_max: float = 2.0
    # Saturation (Scout Mini base limits).
    v_limit: float = 3.0
    v_min: float = 0.0
    omega_limit: float = 2.52
    accel_limit: float = 2.0
    alpha_limit: float = 6.0
    # Prediction: "uniform" = eq. (13) over [0, t_h]; "decay" = eq. (14).
    weighting: str = "uniform"
    # Gauss–Legendre nodes per panel of the predictive average (nav_core.prediction).
    quad_nodes: int = 24
    # Optional cap on each |f_soc,j| [N]; math.inf disables it.
    force_cap: float = math.inf

    def __post_init__(self) -> None:
        positive = ("mass", "inertia", "torque_arm", "tau_d", "beta", "sigma",
                    "beta_t", "beta_b", "v_limit", "omega_limit", "accel_limit",
                    "alpha_limit", "force_cap")
        non_negative = ("alpha", "t_h", "alpha_b", "v_max", "t_cr")
        for name in fields(self):
            value = getattr(self, name.name)
            if name.type in ("float", float):
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise ValueError(f"{name.name}: expected a number, got {value!r}")
                if math.isnan(value):
                    raise ValueError(f"{name.name}: must not be NaN")
                # Only the cap may be infinite (= off); an infinite mass or limit would pass
                # "> 0" and then break every formula (and cannot be stored as JSON).
                if math.isinf(value) and name.name != "force_cap":
                    raise ValueError(f"{name.name}: must be finite, got {value!r}")
                object.__setattr__(self, name.name, float(value))
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)!r}")
        for name in non_negative:
            value = getattr(self, name)
            if not (value >= 0 and math.isfinite(value)):
                raise ValueError(f"{name}: must be finite and >= 0, got {value!r}")
        if not -self.v_limit <= self.v_min <= 0:
            raise ValueError(f"v_min: must lie in [-v_limit, 0], got {self.v_min!r}")
        if self.v_max > self.v_limit:
            raise ValueError(f"v_max: must not exceed v_limit={self.v_limit}, got {self.v_max!r}")
        if self.weighting not in WEIGHTINGS:
            raise ValueError(f"weighting: must be one of {WEIGHTINGS}, got {self.weighting!r}")
        if isinstance(self.quad_nodes, bool) or not isinstance(self.quad_nodes, int) \
                or not 2 <= self.quad_nodes <= 512:
            raise ValueError(f"quad_nodes: must be an integer in [2, 512], got {self.quad_nodes!r}")

    def replace(self, **changes: Any) -> Params:
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], base: Params | None = None) -> Params:
        """Build from a flat mapping (e.g. parsed TOML); unknown keys raise ValueError."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown parameter(s): {', '.join(unknown)}")
        values = dict(values)
        if "force_cap" in values and values["force_cap"] in ("inf", "off", None):
            values["force_cap"] = math.inf
        return dataclasses.replace(base or cls(), **values)


def params_for(variant: Variant, base: Params | None = None) -> Params:
    """Parameters in force for ``variant``: Table I's T_h is 0 for SFM/TSFM.

    The plain variants ignore ``t_h`` anyway; zeroing it keeps what is printed and
    stored identical to the table.
    """
    base = base or Params()
    return base if Variant(variant).predictive else base.replace(t_h=0.0)


def params_to_toml(params: Params, variant: Variant | None = None) -> str:
    """Render as a flat TOML document that ``Params.from_mapping`` accepts back."""
    lines = ["# pedsafe navigator parameters (SI units; defaults = paper Table I)"]
    if variant is not None:
        lines.append(f"# variant: {Variant(variant).value}")
    for f in fields(params):
        value = getattr(params, f.name)
        if isinstance(value, str):
            text = f'"{value}"'
        elif isinstance(value, float) and math.isinf(value):
            text = "inf"
        else:
            text = repr(value)
        lines.append(f"{f.name} = {text}")
    return "\n".join(lines) + "\n"
