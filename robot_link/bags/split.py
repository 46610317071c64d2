"""Where the trials are in a bag: by a markers topic, by cmd_vel activity, or by hand.

A lab's recording usually holds more than trials: the robot standing, being driven back by
teleop, several trials in a row. Three ways to find them, in the order of trust:

- ``markers``: a std_msgs/String topic whose messages ``start`` and ``end`` (any case; also
  ``trial_start``/``trial_end``, ``stop``) bracket each trial;
- explicit windows ``START:END`` [s] from the bag's first message;
- ``cmd_vel`` activity: the spans with a non-zero command, joined across pauses shorter than
  ``pause`` [s], kept when at least ``min_duration`` [s] long. A teleop drive is activity too:
  windows in which no pedestrian was ever tracked are reported and not scored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robot_link.bags.reader import BagError, BagMessages, Role
from robot_link.ros import msgs


@dataclass(frozen=True)
class Window:
    """A trial's span [s] since the bag's first message and how it was found (``markers``,
    ``window``, ``cmd_vel``)."""

    start: float
    end: float
    how: str


def parse_window(text: str) -> tuple[float, float]:
    """``"START:END"`` [s] (relative to the bag's first message); ValueError naming the text."""
    a, sep, b = text.partition(":")
    try:
        lo, hi = float(a), float(b)
    except ValueError:
        lo = hi = math.nan
    if not sep or not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo or lo < 0:
        raise ValueError(f"--window {text!r}: expected START:END in seconds with 0 <= START < END")
    return lo, hi


def by_markers(bag: BagMessages) -> list[Window]:
    events = []
    for m in bag.messages:
        if m.topic.role != Role.MARKERS:
            continue
        try:
            text = str(msgs.decode(m.payload, "std_msgs/msg/String").data).strip().lower()
        except msgs.MessageError:
            continue  # counted as malformed by the replay's report
        if text in ("start", "trial_start"):
            events.append(("start", m.t))
        elif text in ("end", "stop", "trial_end"):
            events.append(("end", m.t))
    out, opened = [], None
    for kind, t in events:
        if kind == "start":
            opened = t  # a start without its end is superseded by the next start
        elif opened is not None:
            out.append(Window(opened, t, "markers"))
            opened = None
    return out


def by_cmd_vel(bag: BagMessages, *, pause: float = 1.0, min_duration: float = 2.0,
               eps: float = 1e-3) -> list[Window]:
    spans: list[list[float]] = []
    last_active = None
    for m in bag.messages:
        if m.topic.role != Role.CMD_VEL:
            continue
        try:
            v, w = msgs.decode_twist(m.payload)
        except msgs.MessageError:
            continue
        active = abs(v) > eps or abs(w) > eps
        if active:
            if spans and last_active is not None and m.t - last_active <= pause:
                spans[-1][1] = m.t
            else:
                spans.append([m.t, m.t])
            last_active = m.t
        elif spans and last_active is not None and spans[-1][1] == last_active:
            spans[-1][1] = m.t  # the first zero after the activity: the robot told to stop
    return [Window(a, b, "cmd_vel") for a, b in spans if b - a >= min_duration]


def windows(bag: BagMessages, *, explicit: list[tuple[float, float]] | None = None,
            markers: bool = False) -> list[Window]:
    """The trials' windows; BagError when the way asked for finds none."""
    if explicit:
        return [Window(a, b, "window") for a, b in explicit]
    if markers:
        out = by_markers(bag)
        if not out:
            raise BagError(f"{bag.path}: the markers topic has no start/end pair")
        return out
    out = by_cmd_vel(bag)
    if not out:
        raise BagError(f"{bag.path}: no cmd_vel activity of 2 s or more (give --window START:END)")
    return out


def select(t: np.ndarray, w: Window) -> np.ndarray:
    """Indices of the samples within the window (both ends included)."""
    return np.flatnonzero((t >= w.start - 1e-9) & (t <= w.end + 1e-9))
