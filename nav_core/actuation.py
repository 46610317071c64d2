"""How the base realises a velocity command, and what its wheel odometry reports of it.

Today's simulation (``BaseResponse`` absent: the ``ideal`` base) realises every command
exactly: the velocity becomes the command and the pose follows its arc. The paper's
Scout Mini follows cmd_vel through its own controller, so a simulated trial that is to
move like the robot needs the base's response:

- a first-order lag toward the command, time constants ``tau_v`` / ``tau_omega`` [s]
  (exact discretisation ``x += (1 - e^{-dt/τ}) (x_cmd - x)``), with the change per step
  capped by the acceleration limits ``accel`` [m/s²] / ``alpha`` [rad/s²] (the Scout
  Mini's figures this project uses: 2.0 m/s², 6.0 rad/s², as nav_core.params);
- wheel odometry (``OdomDrift``): a skid-steer misjudges its own motion, its yaw rate
  most (tyres scrub sideways in a turn) by a scale error, plus a heading-rate bias that
  turns even a straight drive (unequal tyre radii or grip), plus a speed scale error.
  The navigator sees the odometry's pose and velocity (as on the robot); the world, the
  pedestrians and the metrics see the true ones.

The navigator integrates eq. (4) from a velocity (``feedback``): by default its own last
command (``command``: the virtual robot of the paper's dynamics, which the base then
tracks), or the odometry's measured velocity (``measured``, as app.control's loop does
on the robot). The second closes the base's lag inside the heading loop, which eq. (4)
damps only by its ``m b ω v`` term: in facing trials the heading then oscillates after
the evasion and keeps slaloming down the hall (SFM, 30 ms lag in ω: every one of six
trials took over 50 s instead of ~21 s; with odometry drift none reached its goal;
docs/model.md). ``bounded`` is the small fix: the command's feed-forward, kept within
``bound_v`` / ``bound_omega`` of the measurement so that it cannot run away from a base
that does not follow; at the default lags it never binds and drives as ``command`` does.

The lag constants are assumptions, not measurements of the paper's robot (it published
none): 0.15 s and 0.10 s, a plain velocity loop on the motor drivers. The drift defaults
(1 % speed, 3 % yaw rate, 0.1 °/s heading bias while the wheels turn) are likewise
assumed, of the size wheel odometry on a hard floor commonly shows: 0.1 °/s alone puts a
25 s, 30 m run's odometry about 0.5 m sideways of the truth at its end; the emulator
(robot_link.emulator) uses the same model with zero drift by default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

from nav_core.dynamics import step_pose
from nav_core.params import Params

_P = Params()


def _finite(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")


@dataclass(frozen=True)
class OdomDrift:
    """Wheel-odometry errors: the base reports ``v·(1 + scale)`` [m/s] and
    ``ω·(1 + yaw_scale) + heading_bias`` [rad/s] for the true ``v``, ``ω``; the bias acts
    only while the wheels turn (``v`` or ``ω`` non-zero: at rest the encoders count
    nothing). All 0 (the default): exact odometry."""

    heading_bias: float = 0.0
    yaw_scale: float = 0.0
    scale: float = 0.0

    def __post_init__(self) -> None:
        for name in ("heading_bias", "yaw_scale", "scale"):
            _finite(name, getattr(self, name))
        for name in ("yaw_scale", "scale"):
            if getattr(self, name) <= -1.0:
                raise ValueError(f"{name}: must be > -1 (a factor 1 + {name} > 0), got {getattr(self, name)!r}")

    @property
    def exact(self) -> bool:
        return self.heading_bias == 0.0 and self.yaw_scale == 0.0 and self.scale == 0.0


def wheel_odometry(v: float, omega: float, drift: OdomDrift = OdomDrift()) -> tuple[float, float]:
    """The velocities [m/s], [rad/s] the base reports when it truly moves at ``v``, ``omega``."""
    if v == 0.0 and omega == 0.0:
        return 0.0, 0.0
    return v * (1.0 + drift.scale), omega * (1.0 + drift.yaw_scale) + drift.heading_bias


def odom_step(pose, v: float, omega: float, dt: float,
              drift: OdomDrift = OdomDrift()) -> tuple[tuple[float, float, float], tuple[float, float]]:
    """The base's odometry over one ``dt`` [s] of true motion at ``v``, ``omega`` from its
    odom ``pose`` (x, y, θ): ``(new pose, reported (v, ω))``, integrated on the exact arc
    as the truth is (so zero drift reproduces the true pose bit for bit)."""
    v_o, w_o = wheel_odometry(v, omega, drift)
    return step_pose(*(float(p) for p in pose), v_o, w_o, dt), (v_o, w_o)


class Feedback(StrEnum):
    """The velocity eq. (4) is integrated from: the last command, the odometry's, or the
    last command kept within ``bound_v`` / ``bound_omega`` of the odometry's (``bounded``:
    the command's feed-forward while the base follows it, the measurement once it does
    not, e.g. a blocked wheel or a base that has not started)."""

    COMMAND = "command"
    MEASURED = "measured"
    BOUNDED = "bounded"


#: Measured-looking wheel-odometry drift of a skid-steer base (see the module docstring).
SCOUT_DRIFT = OdomDrift(heading_bias=math.radians(0.1), yaw_scale=0.03, scale=0.01)


@dataclass(frozen=True)
class BaseResponse:
    """The base's velocity loop: first-order lags ``tau_v`` [s], ``tau_omega`` [s] (0: none),
    acceleration limits ``accel`` [m/s²], ``alpha`` [rad/s²], its odometry ``odom``, and
    the velocity the navigator integrates from (``feedback``, see the module docstring;
    ``bound_v`` [m/s] and ``bound_omega`` [rad/s] for ``bounded``: twice the lag's own
    tracking error at full acceleration, τ·limit, so a base that follows never binds)."""

    tau_v: float = 0.15
    tau_omega: float = 0.10
    accel: float = _P.accel_limit
    alpha: float = _P.alpha_limit
    odom: OdomDrift = field(default_factory=lambda: SCOUT_DRIFT)
    feedback: Feedback = Feedback.COMMAND
    bound_v: float = 0.6
    bound_omega: float = 1.2

    def __post_init__(self) -> None:
        for name in ("tau_v", "tau_omega", "accel", "alpha", "bound_v", "bound_omega"):
            _finite(name, getattr(self, name))
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)!r}")
        for name in ("accel", "alpha"):
            if getattr(self, name) == 0:
                raise ValueError(f"{name}: must be > 0 (a base that cannot accelerate never moves)")
        if not isinstance(self.odom, OdomDrift):
            raise ValueError(f"odom: expected an OdomDrift, got {type(self.odom).__name__}")
        try:
            object.__setattr__(self, "feedback", Feedback(self.feedback))
        except ValueError:
            raise ValueError(f"feedback: expected one of {[f.value for f in Feedback]}, "
                             f"got {self.feedback!r}") from None

    def integrated_from(self, command: tuple[float, float],
                        measured: tuple[float, float]) -> tuple[float, float]:
        """The (v [m/s], ω [rad/s]) eq. (4) integrates from under ``feedback``, given the
        last command and the odometry's velocity."""
        if self.feedback is Feedback.MEASURED:
            return measured
        if self.feedback is Feedback.COMMAND:
            return command
        (v, w), (v_m, w_m) = command, measured
        return (min(max(v, v_m - self.bound_v), v_m + self.bound_v),
                min(max(w, w_m - self.bound_omega), w_m + self.bound_omega))

    def step(self, v: float, omega: float, v_cmd: float, omega_cmd: float,
             dt: float) -> tuple[float, float]:
        """The velocity [m/s], [rad/s] one ``dt`` [s] later, tracking ``(v_cmd, omega_cmd)``."""
        return (_lag(v, v_cmd, self.tau_v, self.accel * dt, dt),
                _lag(omega, omega_cmd, self.tau_omega, self.alpha * dt, dt))


def _lag(x: float, target: float, tau: float, max_step: float, dt: float) -> float:
    gain = 1.0 if tau == 0 else -math.expm1(-dt / tau)
    return x + min(max(gain * (target - x), -max_step), max_step)
