"""Safety logic shared by every link: watchdogs, E-STOP latch, clamping, teleop deadman.

Pure logic, no threads and no clock: every method takes the monotonic time ``now`` [s]
it should act at, so tests drive it deterministically and SimLink and ZenohLink get
the same behaviour.  The rules (docs/architecture.md, "Safety rules"):

- odometry older than ``odom_timeout`` (0.2 s), any perception source older than
  ``perception_timeout`` (0.3 s), a link that is down, or an active E-STOP makes the
  state not ``ok``; while not ok every command is replaced by zero;
- an E-STOP (from the console, or the base reporting ``vehicle_state == 1``) is latched
  until an experimenter clears it, and cannot be cleared while the base still reports it;
- every command is clamped to :class:`Limits` (non-finite values become zero);
- teleop commands pass only while the deadman is held (re-asserted within a timeout);
- the heartbeat repeats the last command for at most ``command_timeout`` (0.15 s), so a
  control process that dies or hangs has the robot commanded to zero within 200 ms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from nav_core.params import Params

_DEFAULTS = Params()


@dataclass(frozen=True)
class Limits:
    """Hard command limits [m/s], [rad/s]; defaults are the Scout Mini's (nav_core.params)."""

    v_max: float = _DEFAULTS.v_limit
    v_min: float = -_DEFAULTS.v_limit
    omega_max: float = _DEFAULTS.omega_limit
    teleop_v_max: float = 1.0
    teleop_omega_max: float = 1.5

    def __post_init__(self) -> None:
        for name in ("v_max", "omega_max", "teleop_v_max", "teleop_omega_max"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"limits.{name}: must be a finite number >= 0, got {value}")
        if not (math.isfinite(self.v_min) and self.v_min <= 0.0):
            raise ValueError(f"limits.v_min: must be a finite number <= 0, got {self.v_min}")


@dataclass(frozen=True)
class SafetyConfig:
    """Watchdog thresholds [s] and heartbeat rate [Hz].

    ``command_timeout`` plus one heartbeat period stays under the 200 ms stop bound;
    ``deadman_timeout`` is three messages of the console's 20 Hz teleop stream.
    """

    odom_timeout: float = 0.2
    perception_timeout: float = 0.3
    heartbeat_hz: float = 50.0
    command_timeout: float = 0.15
    deadman_timeout: float = 0.15

    def __post_init__(self) -> None:
        for name in ("odom_timeout", "perception_timeout", "heartbeat_hz", "command_timeout",
                     "deadman_timeout"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"safety.{name}: must be a finite number > 0, got {value}")


def clamp_command(v: float, omega: float, limits: Limits, *, teleop: bool = False) -> tuple[float, float]:
    """(v, ω) clamped to the limits; NaN/inf components become 0 (a fault never moves the robot)."""
    v = float(v) if math.isfinite(v) else 0.0
    omega = float(omega) if math.isfinite(omega) else 0.0
    v_hi = min(limits.v_max, limits.teleop_v_max) if teleop else limits.v_max
    v_lo = max(limits.v_min, -limits.teleop_v_max) if teleop else limits.v_min
    w_hi = min(limits.omega_max, limits.teleop_omega_max) if teleop else limits.omega_max
    return min(max(v, v_lo), v_hi), min(max(omega, -w_hi), w_hi)


@dataclass(frozen=True)
class SafetyState:
    """Verdict at one instant. Ages are ``inf`` for a source never seen."""

    ok: bool
    estop: bool
    link_up: bool
    odom_age: float
    perception_age: float
    reasons: tuple[str, ...] = field(default_factory=tuple)
    estop_reason: str | None = None


class Watchdog:
    """Freshness of the inputs, link state and the latched E-STOP.

    ``perception_sources`` names the perception inputs that must all be fresh
    (e.g. both cameras and the lidar); the perception age is that of the oldest.
    Not thread-safe: a link that feeds it from several threads holds a lock.
    """

    def __init__(self, config: SafetyConfig | None = None, perception_sources: tuple[str, ...] = ()) -> None:
        self.config = config or SafetyConfig()
        self._odom_t = -math.inf
        # Kept in name order, so state() lists stale sources in a stable order without sorting.
        self._perception_t = {name: -math.inf for name in sorted(perception_sources)}
        self._link_up = True
        self._estop_reason: str | None = None
        self._base_estop = False
        self._faults: dict[str, str] = {}

    # ----- inputs
    def odom_received(self, now: float) -> None:
        self._odom_t = max(self._odom_t, now)

    def perception_received(self, source: str, now: float) -> None:
        if source not in self._perception_t:
            raise ValueError(f"perception source {source!r} is not one of {sorted(self._perception_t)}")
        self._perception_t[source] = max(self._perception_t[source], now)

    def set_link_up(self, up: bool) -> None:
        self._link_up = bool(up)

    def base_status(self, vehicle_state: int) -> None:
        """Feed scout_status.vehicle_state: 1 latches an E-STOP, 2 (exception) faults while present."""
        self._base_estop = vehicle_state == 1
        self.set_fault("base", "base exception (scout_status vehicle_state=2)" if vehicle_state == 2 else None)
        if self._base_estop and self._estop_reason is None:
            self._estop_reason = "base e-stop (scout_status vehicle_state=1)"

    def set_fault(self, source: str, reason: str | None) -> None:
        """A non-latched fault of ``source`` (None clears it), e.g. a perception exception."""
        if reason is None:
            self._faults.pop(source, None)
        else:
            self._faults[source] = reason

    def estop(self, reason: str = "console") -> None:
        """Latch an E-STOP (idempotent: the first reason is kept)."""
        if self._estop_reason is None:
            self._estop_reason = f"e-stop ({reason})"

    def clear_estop(self) -> bool:
        """Release the latch; refused (False) while the base itself still reports its E-STOP."""
        if self._base_estop:
            return False
        self._estop_reason = None
        return True

    # ----- verdict
    def odom_age(self, now: float) -> float:
        return now - self._odom_t

    def perception_age(self, now: float) -> float:
        if not self._perception_t:
            return 0.0
        return now - min(self._perception_t.values())

    def state(self, now: float) -> SafetyState:
        cfg = self.config
        reasons: list[str] = []
        odom_age, perception_age = self.odom_age(now), self.perception_age(now)
        if not self._link_up:
            reasons.append("link down")
        if self._estop_reason is not None:
            reasons.append(self._estop_reason)
        if self._faults:  # on every tick, where there are usually none
            reasons.extend(reason for _, reason in sorted(self._faults.items()))
        if odom_age > cfg.odom_timeout:
            reasons.append("no odometry" if math.isinf(odom_age) else f"stale odometry ({odom_age * 1e3:.0f} ms)")
        for name, t in self._perception_t.items():
            age = now - t
            if age > cfg.perception_timeout:
                reasons.append(f"no {name}" if math.isinf(age) else f"stale {name} ({age * 1e3:.0f} ms)")
        return SafetyState(
            ok=not reasons, estop=self._estop_reason is not None, link_up=self._link_up,
            odom_age=odom_age, perception_age=perception_age, reasons=tuple(reasons),
            estop_reason=self._estop_reason,
        )

    def next_stale(self, now: float) -> float:
        """The earliest time after ``now`` at which an input fresh now turns stale (odometry
        at its arrival + ``odom_timeout``, a perception source at its + ``perception_timeout``);
        ``inf`` if none will. A link's heartbeat wakes then, so the zero goes out at the
        threshold rather than up to a heartbeat after it."""
        cfg = self.config
        times = [self._odom_t + cfg.odom_timeout, *(t + cfg.perception_timeout for t in self._perception_t.values())]
        future = [t for t in times if math.isfinite(t) and t > now]
        return min(future, default=math.inf)

    def gate(self, v: float, omega: float, limits: Limits, now: float, *, teleop: bool = False) -> tuple[float, float]:
        """The command to send: clamped if everything is ok, zero otherwise."""
        if not self.state(now).ok:
            return 0.0, 0.0
        return clamp_command(v, omega, limits, teleop=teleop)


class Deadman:
    """Teleop enable: held while re-asserted at least every ``timeout`` seconds.

    The console sends ``hold(now)`` while the experimenter keeps the button down;
    a dropped connection simply stops the holds, so the robot stops by itself.
    """

    def __init__(self, timeout: float = SafetyConfig.deadman_timeout) -> None:
        if not (math.isfinite(timeout) and timeout > 0.0):
            raise ValueError(f"deadman_timeout: must be a finite number > 0, got {timeout}")
        self.timeout = timeout
        self._held_at = -math.inf

    def hold(self, now: float) -> None:
        self._held_at = now

    def release(self) -> None:
        self._held_at = -math.inf

    def held(self, now: float) -> bool:
        return 0.0 <= now - self._held_at <= self.timeout

    def filter(self, v: float, omega: float, limits: Limits, now: float) -> tuple[float, float]:
        """Teleop command clamped to the teleop limits, or zero if the deadman is not held."""
        if not self.held(now):
            return 0.0, 0.0
        return clamp_command(v, omega, limits, teleop=True)
