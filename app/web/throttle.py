"""Per-client backoff and lockout of wrong passwords (``LoginGuard``).

Why a module of its own: 200 concurrent wrong logins must not slow the E-STOP. The delay
``LoginGuard.failed`` returns is awaited by the login endpoint (``asyncio.sleep``), so a
guess holds no thread; the lockout refuses further logins from that client address only,
and the E-STOP needs no login, so no lockout can reach it. Pure logic with the monotonic
time ``now`` [s] passed in (app/control/pacing.py has the message-rate limits).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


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
