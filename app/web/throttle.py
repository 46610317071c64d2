"""Limits on what one client can make the server do: message rates, password guesses, stale teleop.

Why a module of its own: a flood on one endpoint must not delay the E-STOP (a teleop
socket sending as fast as it can, hundreds of concurrent wrong logins), and the rules
that prevent it are pure logic worth testing with explicit times, like
robot_link/safety.py: every method takes the monotonic time ``now`` [s] it acts at.

* :class:`TokenBucket`: at most ``rate`` events per second on average, ``burst`` at once
  (teleop messages, viser client messages).
* :class:`LoginGuard`: per-client backoff and lockout of wrong passwords. The delay is
  awaited by the caller (``asyncio.sleep``), so a guess holds no thread; the E-STOP needs
  no login, so no lockout can reach it.
* :class:`SendClock`: a client's send times mapped onto our clock, so the teleop deadman
  counts from when a message was *sent*: a backlog of queued messages cannot keep the
  robot moving after the sender stopped.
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


@dataclass(frozen=True)
class LoginPolicy:
    """Wrong-password handling per client: ``base_delay_s`` doubled per recent failure up to
    ``max_delay_s``; ``lockout_after`` failures within ``window_s`` lock the client out for
    ``lockout_s`` (a right password then is refused too: that is what stops guessing)."""

    base_delay_s: float = 0.25
    max_delay_s: float = 4.0
    window_s: float = 300.0
    lockout_after: int = 10
    lockout_s: float = 300.0

    def __post_init__(self) -> None:
        for name in ("base_delay_s", "max_delay_s", "window_s", "lockout_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"login.{name}: must be a finite number >= 0, got {value!r}")
        if self.lockout_after < 1:
            raise ValueError(f"login.lockout_after: must be >= 1, got {self.lockout_after!r}")


class LoginGuard:
    """Failures per client key (its address). Not thread-safe: used from the event loop."""

    MAX_CLIENTS = 10_000  # forgotten oldest-first beyond this, so the table cannot grow without bound

    def __init__(self, policy: LoginPolicy | None = None) -> None:
        self.policy = policy or LoginPolicy()
        self._failures: dict[str, list[float]] = {}
        self._locked_until: dict[str, float] = {}

    def locked_for(self, client: str, now: float) -> float:
        """Seconds the client is still locked out (0: it may try)."""
        until = self._locked_until.get(client, -math.inf)
        if until <= now:
            self._locked_until.pop(client, None)
            return 0.0
        return until - now

    def failed(self, client: str, now: float) -> float:
        """Record a wrong password; returns the delay [s] to wait before answering."""
        p = self.policy
        recent = [t for t in self._failures.get(client, ()) if now - t < p.window_s]
        recent.append(now)
        self._failures.pop(client, None)
        self._failures[client] = recent  # re-inserted: the dict stays in least-recent order
        while len(self._failures) > self.MAX_CLIENTS:
            self._failures.pop(next(iter(self._failures)))
        if len(recent) >= p.lockout_after:
            self._locked_until[client] = now + p.lockout_s
        return min(p.max_delay_s, p.base_delay_s * 2.0 ** (len(recent) - 1))

    def succeeded(self, client: str) -> None:
        self._failures.pop(client, None)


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
