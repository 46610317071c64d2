"""Bring your own navigator: the ``Navigator`` protocol, the paper's four behind it, a loader.

Why it exists: the simulator, the campaign, the console's study and the control loop ran
the social-force law only. Anything with a ``step`` of the shape below now runs there too,
as one more variant, blinded and scored like the paper's four:

    step(state, ped_pos, ped_vel, walls, goal, dt) -> NavOutput

``state`` a ``RobotState``; ``ped_pos``/``ped_vel`` (N, 2) the pedestrians seen [m], [m/s];
``walls`` (K, 2, 2) [m]; ``goal`` (2,) [m]; ``dt`` the control period [s]. The callers
(``step_navigator``, ``step_batch``) apply the input rule of nav_core.inputs first, so a
navigator sees only finite rows of pedestrians that are seen. The command is
``NavOutput.v_cmd`` [m/s] and ``omega_cmd`` [rad/s]; the force fields are the optional
breakdown the views draw (``command_output`` fills them with zeros for a navigator that
has none, with the PTTC of eq. (5) computed for it).

A navigator that can step B robots at once offers ``step_batch(x, y, theta, v, omega,
ped_pos, ped_vel, walls, goal, dt)`` (``BatchNavigator``; arguments as ``navigate_batch``'s);
otherwise the batch simulator steps it robot by robot. Navigators should be pure functions
of their arguments: the lockstep simulator steps one instance for many independent trials.

``load_navigator("package.module:Name")`` imports one (a class is instantiated without
arguments); ``navigator_for`` also takes the paper's variant names.
"""

from __future__ import annotations

import importlib
import math
import re
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from nav_core.forces import pttc
from nav_core.inputs import checked_batch, checked_pedestrians, checked_walls_goal, expand_rows
from nav_core.navigator import NavOutput, navigate, navigate_batch
from nav_core.params import Params, Variant, params_for
from nav_core.state import RobotState

PAPER_VARIANTS = tuple(v.value for v in Variant)
_SPEC = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*$")


@runtime_checkable
class Navigator(Protocol):
    """Robot state, pedestrians, walls and goal in; a command (and optional forces) out."""

    def step(self, state: RobotState, ped_pos: np.ndarray, ped_vel: np.ndarray,
             walls: np.ndarray, goal: np.ndarray, dt: float) -> NavOutput: ...


@runtime_checkable
class BatchNavigator(Protocol):
    """A navigator that also steps B robots at once (arrays with a leading batch axis)."""

    def step(self, state: RobotState, ped_pos: np.ndarray, ped_vel: np.ndarray,
             walls: np.ndarray, goal: np.ndarray, dt: float) -> NavOutput: ...

    def step_batch(self, x, y, theta, v, omega, ped_pos, ped_vel, walls, goal,
                   dt: float) -> NavOutput: ...


@dataclass(frozen=True)
class SocialForce:
    """One of the paper's four navigators (``navigate``) behind the ``Navigator`` protocol;
    ``params`` default to Table I (T_h zeroed for SFM/TSFM, ``params_for``)."""

    variant: Variant
    params: Params | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "variant", Variant(self.variant))
        object.__setattr__(self, "params", params_for(self.variant, self.params))

    @property
    def name(self) -> str:
        return self.variant.value

    def step(self, state, ped_pos, ped_vel, walls, goal, dt: float) -> NavOutput:
        return navigate(state, ped_pos, ped_vel, walls, goal, self.params, self.variant, dt)

    def step_batch(self, x, y, theta, v, omega, ped_pos, ped_vel, walls, goal, dt: float) -> NavOutput:
        return navigate_batch(x, y, theta, v, omega, ped_pos, ped_vel, walls, goal, self.params,
                              self.variant, dt)


def navigator_name(nav: Navigator) -> str:
    """The label a navigator's trials carry: its ``name`` attribute (optional in the
    protocol), else its class name."""
    name = getattr(nav, "name", None)  # optional by design: a plain class needs none
    return str(name) if name else type(nav).__name__


def variant_label(variant: Variant | str) -> str:
    """A trial's variant as text: the paper's name (``"PTSFM"``) or a custom navigator's label."""
    return variant.value if isinstance(variant, Variant) else str(variant)


def load_navigator(spec: str) -> Navigator:
    """The navigator named ``"package.module:Name"`` (a class is instantiated without
    arguments; an object with ``step`` is used as it is). ValueError, one line, saying what
    is wrong: the form, the import, the attribute, or that it has no ``step``."""
    if not isinstance(spec, str) or not _SPEC.match(spec):
        raise ValueError(f"navigator: expected 'package.module:Name', got {spec!r}")
    module_name, attr = spec.split(":")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # an ImportError or the module's own failure, said in one line
        raise ValueError(f"navigator: cannot import {module_name!r} ({type(exc).__name__}: "
                         f"{' '.join(str(exc).split())})") from None
    try:
        target = getattr(module, attr)
    except AttributeError:
        raise ValueError(f"navigator: module {module_name!r} has no {attr!r}") from None
    if isinstance(target, type):
        try:
            target = target()
        except Exception as exc:
            raise ValueError(f"navigator: {spec} could not be created without arguments "
                             f"({type(exc).__name__}: {exc})") from None
    if not isinstance(target, Navigator):
        raise ValueError(f"navigator: {spec} is not a Navigator "
                         "(no step(state, ped_pos, ped_vel, walls, goal, dt) method)")
    return target


def navigator_for(which, params: Params | None = None) -> Navigator:
    """A ``Navigator`` from a paper variant (Variant or its name: ``SocialForce`` with
    ``params``), a ``"package.module:Name"`` spec, or a Navigator (returned as it is)."""
    if isinstance(which, Variant) or (isinstance(which, str) and which.upper() in PAPER_VARIANTS):
        return SocialForce(Variant(which.upper() if isinstance(which, str) else which), params)
    if isinstance(which, str):
        return load_navigator(which)
    if isinstance(which, Navigator):
        return which
    raise ValueError(f"navigator: expected a variant name, 'package.module:Name' or a Navigator, "
                     f"got {type(which).__name__}")


def command_output(state: RobotState, ped_pos: np.ndarray, ped_vel: np.ndarray, n_walls: int,
                   v_cmd: float, omega_cmd: float) -> NavOutput:
    """A ``NavOutput`` for a navigator without a force breakdown: zero forces (the views
    draw no arrows), ``v_des`` the commanded velocity v_cmd e_θ [m/s] and the PTTC of each
    pedestrian, eq. (5) [s], for the views and the recordings."""
    heading = np.array((math.cos(state.theta), math.sin(state.theta)))
    d = np.array((state.x, state.y)) - ped_pos
    tc = pttc(d, ped_vel - state.v * heading)
    return NavOutput(force=np.zeros(2), f_des=np.zeros(2), f_soc=np.zeros((len(ped_pos), 2)),
                     f_bnd=np.zeros((n_walls, 2)), s=0.0, v_des=float(v_cmd) * heading, pttc=tc,
                     f_m=0.0, f_n=0.0, v_cmd=float(v_cmd), omega_cmd=float(omega_cmd))


def step_navigator(nav: Navigator, state: RobotState, ped_pos, ped_vel, walls, goal,
                   dt: float = 0.02, *, ped_seen=None) -> NavOutput:
    """One tick of ``nav`` under the input rule (nav_core.inputs): rows marked unseen in
    ``ped_seen`` are left out (their ``f_soc`` 0, ``pttc`` +inf in the result); any other
    non-finite input is a ValueError naming it."""
    if isinstance(nav, SocialForce):  # navigate applies the rule itself
        return navigate(state, ped_pos, ped_vel, walls, goal, nav.params, nav.variant, dt,
                        ped_seen=ped_seen)
    pos, vel, seen = checked_pedestrians(ped_pos, ped_vel, ped_seen)
    walls, goal = checked_walls_goal(walls, goal)
    if not all(math.isfinite(float(getattr(state, k))) for k in ("x", "y", "theta", "v", "omega")):
        raise ValueError(f"state: not finite ({state})")
    out = nav.step(state, pos, vel, walls, goal, dt)
    if seen is None:
        return out
    return NavOutput(force=out.force, f_des=out.f_des, f_soc=expand_rows(np.asarray(out.f_soc), seen, 0.0),
                     f_bnd=out.f_bnd, s=out.s, v_des=out.v_des,
                     pttc=expand_rows(np.asarray(out.pttc), seen, math.inf), f_m=out.f_m, f_n=out.f_n,
                     v_cmd=out.v_cmd, omega_cmd=out.omega_cmd)


_FIELDS = ("force", "f_des", "f_soc", "f_bnd", "s", "v_des", "pttc", "f_m", "f_n", "v_cmd", "omega_cmd")


def step_batch(nav: Navigator, x, y, theta, v, omega, ped_pos, ped_vel, walls, goal,
               dt: float = 0.02, *, ped_seen=None) -> NavOutput:
    """``nav`` for B robots (arguments as ``navigate_batch``'s): its own ``step_batch`` if it
    has one (``BatchNavigator``), else ``step`` robot by robot, stacked along a batch axis."""
    if isinstance(nav, SocialForce):
        return nav.step_batch(x, y, theta, v, omega, ped_pos, ped_vel, walls, goal, dt) \
            if ped_seen is None else navigate_batch(x, y, theta, v, omega, ped_pos, ped_vel, walls, goal,
                                                    nav.params, nav.variant, dt, ped_seen=ped_seen)
    state, pos, vel, walls, goal, seen = checked_batch((x, y, theta, v, omega), ped_pos, ped_vel,
                                                       walls, goal, ped_seen)
    if seen is None and isinstance(nav, BatchNavigator):
        return nav.step_batch(*state, pos, vel, walls, goal, dt)
    rows = []
    for b in range(len(state[0])):
        keep = slice(None) if seen is None else seen[b]
        robot = RobotState(*(float(s[b]) for s in state))
        out = nav.step(robot, pos[b][keep], vel[b][keep], walls if walls.ndim == 3 else walls[b], goal[b], dt)
        rows.append(out if seen is None else NavOutput(
            **{**{k: getattr(out, k) for k in _FIELDS},
               "f_soc": expand_rows(np.asarray(out.f_soc), seen[b], 0.0),
               "pttc": expand_rows(np.asarray(out.pttc), seen[b], math.inf)}))
    return NavOutput(**{k: np.array([np.asarray(getattr(r, k), float) for r in rows]) for k in _FIELDS})
