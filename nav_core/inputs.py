"""The navigator's input rule: unseen pedestrians are marked, everything else is finite.

Why a module of its own: a NaN pedestrian position used to flow through the force laws into
a NaN command (and a PTTC of +inf), which the base's safety clamp turned into a silent
stop. One rule now holds for the scalar ``navigate``, the batch ``navigate_batch`` and every
``Navigator`` (nav_core.navigators):

* a pedestrian that is not seen at this instant is passed with ``ped_seen[j] = False`` (its
  row may hold anything, NaN included) or left out of the arrays; a masked pedestrian gives
  exactly the command of leaving it out;
* any other non-finite number — in ``ped_pos``, ``ped_vel`` (rows marked seen), ``walls``,
  ``goal`` or the robot's state — is a ``ValueError`` naming the argument and the row, e.g.
  ``ped_pos[2]: not finite ([nan, 1.0]) ...``.

The all-finite case costs one reduction (a sum is finite only if every term is); only a
failing check looks for the offending row.
"""

from __future__ import annotations

import math

import numpy as np

from nav_core.state import as_points, as_segments

_HINT = "; mark a pedestrian that is not seen with ped_seen=False instead"


def first_bad_row(a: np.ndarray, lead: int = 1) -> tuple[int, ...] | None:
    """Index (over the first ``lead`` axes) of the first row of ``a`` holding a non-finite
    number, or None if all are finite."""
    bad = ~np.isfinite(a).reshape(a.shape[:lead] + (-1,)).all(axis=-1)
    if not bad.any():
        return None
    return tuple(int(i) for i in np.argwhere(bad)[0])


def _refuse(name: str, a: np.ndarray, lead: int = 1, hint: str = "") -> None:
    """ValueError naming ``name`` and its first non-finite row (nothing if all finite)."""
    row = first_bad_row(a, lead)
    if row is not None:
        index = ", ".join(map(str, row))
        raise ValueError(f"{name}[{index}]: not finite ({np.asarray(a[row]).tolist()}){hint}")


def seen_mask(ped_seen, shape: tuple[int, ...]) -> np.ndarray | None:
    """``ped_seen`` as a bool array of ``shape`` ((N,) or (B, N)), or None (all seen)."""
    if ped_seen is None:
        return None
    seen = np.asarray(ped_seen)
    if seen.dtype != bool:
        raise ValueError(f"ped_seen: expected booleans, got dtype {seen.dtype}")
    if seen.shape != shape:
        raise ValueError(f"ped_seen: expected shape {shape}, got {seen.shape}")
    return seen


def checked_pedestrians(ped_pos, ped_vel, ped_seen=None
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(N, 2) positions [m] and velocities [m/s] of the pedestrians seen, and the (N,) mask
    they were taken with (None: all seen). ValueError on a bad shape or a non-finite seen row."""
    pos = as_points(ped_pos, "ped_pos")
    vel = as_points(ped_vel, "ped_vel")
    if vel.shape != pos.shape:
        raise ValueError(f"ped_vel: shape {vel.shape} does not match ped_pos {pos.shape}")
    seen = seen_mask(ped_seen, pos.shape[:1])
    if seen is not None and not seen.all():
        pos, vel = pos[seen], vel[seen]
    else:
        seen = None
    if not math.isfinite(pos.sum() + vel.sum()):
        _refuse("ped_pos", pos if seen is None else _original_rows(pos, seen), hint=_HINT)
        _refuse("ped_vel", vel if seen is None else _original_rows(vel, seen), hint=_HINT)
    return pos, vel, seen


def _original_rows(kept: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """``kept`` rows put back at their original index (NaN-free fill elsewhere), so an error
    names the row the caller passed, not its index among the seen ones."""
    full = np.zeros((len(seen),) + kept.shape[1:])
    full[seen] = kept
    return full


def checked_walls_goal(walls, goal) -> tuple[np.ndarray, np.ndarray]:
    """(K, 2, 2) wall segments [m] and the (2,) goal [m], all finite (walls have no mask: a
    wall that is not known is left out)."""
    walls = as_segments(walls)
    goal = np.asarray(goal, dtype=float)
    if goal.shape != (2,):
        raise ValueError(f"goal: expected shape (2,), got {goal.shape}")
    if not math.isfinite(walls.sum() + goal.sum()):
        _refuse("walls", walls)
        if not np.isfinite(goal).all():
            raise ValueError(f"goal: not finite ({goal.tolist()})")
    return walls, goal


def expand_rows(values: np.ndarray, seen: np.ndarray | None, fill: float) -> np.ndarray:
    """Per-pedestrian results of the seen rows back at their places among all N, ``fill``
    (0 N for a force, +inf s for a PTTC) for the unseen."""
    if seen is None:
        return values
    full = np.full(seen.shape + values.shape[1:], fill)
    full[seen] = values
    return full


_STATE_NAMES = ("x", "y", "theta", "v", "omega")


def checked_batch(state: tuple, ped_pos, ped_vel, walls, goal, ped_seen=None):
    """The batch inputs as arrays, finite where it matters; unseen pedestrians replaced by
    a harmless stand-in (at rest with the robot, 1000 km away: every law gives exactly 0
    and PTTC +inf there) and the (B, N) mask returned to zero their rows afterwards.

    ``state`` (x, y, θ, v, ω) each (B,); ``ped_pos``/``ped_vel`` (B, N, 2); ``walls``
    (K, 2, 2) or (B, K, 2, 2); ``goal`` (B, 2). ValueError names e.g. ``ped_pos[3, 0]``
    (robot 3, pedestrian 0) or ``x[3]``.
    """
    arrays = [np.asarray(s, dtype=float) for s in state]
    pos = np.asarray(ped_pos, dtype=float)
    vel = np.asarray(ped_vel, dtype=float)
    walls = np.asarray(walls, dtype=float)
    goal = np.asarray(goal, dtype=float)
    seen = seen_mask(ped_seen, pos.shape[:2])
    if seen is not None and seen.all():
        seen = None
    if seen is not None:
        unseen = ~seen[..., None]
        x, y, theta, v = arrays[:4]
        far = np.stack((x + 1e6, y), axis=-1)[:, None, :]
        rest = np.stack((v * np.cos(theta), v * np.sin(theta)), axis=-1)[:, None, :]
        pos = np.where(unseen, far, pos)
        vel = np.where(unseen, rest, vel)
    total = sum(a.sum() for a in arrays) + pos.sum() + vel.sum() + walls.sum() + goal.sum()
    if not math.isfinite(total):
        for name, a in zip(_STATE_NAMES, arrays):
            _refuse(name, a.reshape(-1, 1))
        _refuse("ped_pos", pos, lead=2, hint=_HINT)
        _refuse("ped_vel", vel, lead=2, hint=_HINT)
        _refuse("walls", walls, lead=walls.ndim - 2)
        _refuse("goal", goal)
    return arrays, pos, vel, walls, goal, seen
