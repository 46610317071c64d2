"""The simulated pedestrians' shared constants (``PedModel``), apart from their law.

Why it exists: the constants are read by the law of motion (nav_core.ped_law, for a
lockstep batch of trials), its one-pedestrian transcription (nav_core.ped_one), the
crowd entry points (nav_core.pedestrian) and the settings files (nav_core.ped_settings);
one frozen value imported by all of them keeps them from drifting. The meaning of every
constant and the sources of the default values are in nav_core.pedestrian's docstring.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

__all__ = ["DEFAULT_MODEL", "PLAIN_HELBING", "PedModel"]


@dataclass(frozen=True)
class PedModel:
    """Constants shared by every simulated pedestrian (SI units; see module docstring)."""

    radius: float = 0.25          # body radius r [m]
    robot_radius: float = 0.35    # robot footprint radius [m]
    a_ped: float = 2.1            # A [m/s²], Helbing & Molnár 1995
    b_ped: float = 0.3            # B [m]
    a_wall: float = 10.0          # A_w [m/s²]
    b_wall: float = 0.2           # B_w [m]
    a_robot: float = 2.1          # short-range robot repulsion [m/s²]
    b_robot: float = 0.3          # [m]
    anisotropy: float = 0.35      # λ
    anticipation: bool = True     # False: plain Helbing walker
    evade_speed_max: float = 0.8  # u_max [m/s]
    evade_gain: float = 2.0       # k
    t_margin: float = 1.0         # [s]
    t_min: float = 0.5            # urgency floor [s]
    side_bias: float = 0.15       # b [m]
    t_commit: float = 1.5         # the side preference fades out below this t* [s]
    slowdown: float = 0.15        # max fractional speed reduction while the robot threatens
    fov_deg: float = 100.0        # half-angle of the field of view [deg]
    hearing_range: float = 2.0    # the robot is noticed this close even from behind [m]
    ramp_t: float = 1.0           # soft gate width beyond the horizon [s]
    ramp_r: float = 2.0           # soft gate width beyond the range [m]
    ped_clearance: float = 0.75   # wanted centre distance to another pedestrian [m]
    ped_range: float = 6.0        # pedestrians farther than this are ignored [m]
    ped_share: float = 0.5        # each of two pedestrians takes half the evasion
    k_body: float = 1500.0        # body compression between pedestrians [1/s²]
    wall_comfort: float = 0.6     # centre distance below which evasion toward a wall is cut [m]
    noise: float = 0.05           # σ of the acceleration noise [m/s²]
    speed_cap: float = 1.3        # max speed / v0
    goal_tolerance: float = 0.3   # [m]

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "anticipation":
                if not isinstance(value, bool):
                    raise ValueError(f"anticipation: expected a bool, got {value!r}")
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value < 0:
                raise ValueError(f"{f.name}: must be a finite number >= 0, got {value!r}")
        for name in ("radius", "b_ped", "b_wall", "b_robot", "t_min", "ramp_t", "ramp_r",
                     "speed_cap"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)!r}")
        for name in ("anisotropy", "ped_share"):
            if getattr(self, name) > 1:
                raise ValueError(f"{name}: must lie in [0, 1], got {getattr(self, name)!r}")

    def replace(self, **changes) -> PedModel:
        """The named constants changed, every other one kept."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], base: PedModel | None = None) -> PedModel:
        """``base`` (default: ``DEFAULT_MODEL``'s values) with ``values`` merged in, e.g. the
        ``[model]`` table of ``--ped-params``; ValueError naming an unknown or invalid key."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown model constant(s): {', '.join(unknown)}")
        return dataclasses.replace(base or cls(), **values)


DEFAULT_MODEL = PedModel()
PLAIN_HELBING = PedModel(anticipation=False)
