"""Pacing of what reaches the control loop from outside: how often a client may send
(``TokenBucket``) and when its messages were sent (``SendClock``); and of what the server
sends at a fixed rate (``Metronome``: the telemetry socket).

Why a module of its own: a flood on one socket (teleop, the 3D view) must neither delay
the E-STOP nor perturb the 50 Hz loop, and a teleop backlog must not keep the robot moving
after its sender stopped. Pure logic with the monotonic time ``now`` [s] passed in, like
robot_link/safety.py, so tests give explicit times. Used by the teleop socket
(app/web/routes/teleop.py) and the 3D view's guard (app/view/guard.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class TokenBucket:
    """``rate`` [1/s] tokens refilled continuously up to ``burst``; ``take(now)`` spends one."""

    rate: float
    burst: float
    _tokens: float = math.nan
    _t: float = -math.inf

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0 and math.isfinite(self.burst) and self.burst >= 1):
            raise ValueError(f"rate/burst: must be > 0 / >= 1, got {self.rate!r}/{self.burst!r}")
        self._tokens = self.burst

    def take(self, now: float) -> bool:
        """True (and one token spent) if the event is within the rate, False if over it."""
        if math.isfinite(self._t):
            self._tokens = min(self.burst, self._tokens + max(0.0, now - self._t) * self.rate)
        self._t = now
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        return False


class SendClock:
    """A client's send times [s, its clock] as times on ours.

    The offset between the clocks is estimated as the smallest ``arrival - sent`` seen (the
    message that came through fastest), so ``local(sent, arrival) <= arrival`` and a message
    that waited in a queue maps to when it was sent. The estimate may rise by at most
    ``drift`` seconds per second, so a client clock slower than ours (ppm) is followed while
    a backlog, which grows at the rate messages queue up, is not mistaken for drift.
    """

    def __init__(self, drift: float = 1e-3) -> None:
        self.drift = drift
        self._offset = math.inf
        self._t = -math.inf

    def local(self, sent: float, arrival: float) -> float:
        off = arrival - sent
        if math.isfinite(self._offset):
            off = min(off, self._offset + self.drift * max(0.0, arrival - self._t))
        self._offset, self._t = off, arrival
        return sent + off


class Metronome:
    """Due times every ``period`` [s] on a fixed grid from the first ``wait(now)``, so the
    rate does not drift with the work done between beats (a sleep of ``period`` after each
    message sends fewer than 1/period per second); a beat more than a period late restarts
    the grid rather than sending a burst to catch up."""

    def __init__(self, period: float) -> None:
        if not (math.isfinite(period) and period > 0):
            raise ValueError(f"period: must be > 0, got {period!r}")
        self.period = period
        self._due = math.nan

    def wait(self, now: float) -> float:
        """How long [s] to wait from ``now`` until the next beat (0: it is due)."""
        if math.isnan(self._due):
            self._due = now
        self._due += self.period
        if now - self._due > self.period:
            self._due = now
        return max(0.0, self._due - now)
