"""SimLink: the embedded simulator behind the RobotLink interface.

A thread advances ``nav_core.sim`` in fixed 20 ms (50 Hz) steps of simulated time,
paced at ``time_scale`` × real time (10 runs ten times faster than the wall clock;
``autostart=False`` leaves the stepping to ``step()``, for tests and batch use).
While something drives it (a command or stop within ``LOCK_GRACE`` wall seconds), each
step after the first also waits for the driver's next command, and the control loop
ticks on each step (``wait_for_odometry``, as on the real link): one tick per step. A
loop that cannot keep up with ``time_scale`` (a slow machine at 20×) then slows the world
down instead of missing steps, so a simulated trial's outcome does not depend on the
machine. A driver that stops commanding (a hung loop) lets the world run on after
``LOCK_GRACE``, and the base's command timeout then stops the robot as on the real one.
Every timestamp the link reports (``Observation.t``, the stamps, ``now()``) is its
own simulated monotonic clock, which never goes back, not even across ``reset``.

The simulated base behaves like the Scout Mini's controller: it clamps the command
to ±3.0 m/s and ±2.52 rad/s (``robot_link.safety.Limits``), ramps toward it at the
acceleration limits of nav_core.params (2.0 m/s², 6.0 rad/s²), and falls back to a
zero command ``command_timeout`` (0.5 s, simulated) after the last one.  ``stop()``
zeroes the command now; ``estop()`` latches a zero command (and reports it in
``health()``, as the real base's E-STOP does) until ``clear_estop()``.

``sim`` (nav_core.sensing.SimModel) makes it sense and move like the paper's robot:
``sensing = perception`` runs an observer per trial (``observers``, e.g.
robot_link.sim_sensing.PerceptionObservers) on each step, and ``observe()`` returns its
tracks and mapped walls instead of the truth (the truth stays in ``truth_ped_*``;
``reset_perception`` forgets them); a ``BaseResponse`` replaces the ramp by its lag and
acceleration limits. SimLink keeps exact odometry (its recordings pair the robot's pose
with the true pedestrians); nav_core.sim's lockstep trials also drift.

``realtime_priority`` (``pedsafe serve --realtime PRIO``; 0: off) runs the world's thread at
SCHED_FIFO, and the control loop's threads join it (``promote_thread``; the E-STOP
listener runs real-time below it), as on the real robot with robot.toml ``[realtime]``: the world and
the loop then wait for no ordinary thread to get a core. They still share the GIL with the
web server in the same process (robot_link/realtime.py; bench/bench_loop_load.py measures
what that leaves).

Trials: ``reset(scenario, seed, traits)`` puts the robot at rest at the start pose
and the pedestrians at theirs, standing, until ``set_pedestrians_active(True)``
(the trial starts; scenario start times count from then).  The scenario jitter,
traits (if not given) and pedestrian noise come from ``seed`` exactly as in
``nav_core.sim.run_trial``.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time

import numpy as np

from nav_core.params import Params
from nav_core.pedestrian import DEFAULT_MODEL, PedModel
from nav_core.scenarios import Scenario, make_scenario
from nav_core.sensing import EXACT, Sensing, SimModel, Truth
from nav_core.sim import World, make_world, trial_streams, world_step
from robot_link.base import Health, Observation
from robot_link.realtime import RealtimeReport, promote_current
from robot_link.safety import Limits, clamp_command

_MAX_LAG = 0.1  # wall seconds the pacing may fall behind before it stops catching up
LOCK_GRACE = 0.4  # wall seconds a step waits for the next command of a driver that commanded this recently
# (a tick on a loaded 2-core machine took > 0.1 s: the world then ran on without its command and
# the trial came out different; below the stall watch's 0.5 s, which stops a hung loop itself)


class SimLink:
    """RobotLink over the simulated world (see module docstring)."""

    lockstep = True  # robot_link.base.SteppedWorld: the control loop ticks once per step

    def __init__(self, scenario_name: str | Scenario = "facing", seed: int = 0,
                 time_scale: float = 1.0, traits=None, *, dt: float = 0.02,
                 command_timeout: float = 0.5, limits: Limits | None = None,
                 params: Params | None = None, model: PedModel = DEFAULT_MODEL,
                 n_peds: int | None = None, autostart: bool = True, sim: SimModel = EXACT,
                 observers=None, realtime_priority: int = 0) -> None:
        if isinstance(time_scale, bool) or not isinstance(time_scale, (int, float)) \
                or not (0 < time_scale < math.inf):
            raise ValueError(f"time_scale: must be a finite number > 0, got {time_scale!r}")
        if not (isinstance(dt, (int, float)) and 0 < dt <= 0.5):
            raise ValueError(f"dt: must lie in (0, 0.5] s, got {dt!r}")
        if not (isinstance(command_timeout, (int, float)) and command_timeout > 0):
            raise ValueError(f"command_timeout: must be > 0, got {command_timeout!r}")
        if not isinstance(sim, SimModel):
            raise ValueError(f"sim: expected a SimModel, got {type(sim).__name__}")
        if sim.sensing is Sensing.PERCEPTION and observers is None:
            raise ValueError("observers: sensing 'perception' needs an observer factory")
        if isinstance(realtime_priority, bool) or not isinstance(realtime_priority, int) \
                or not 0 <= realtime_priority <= 99:
            raise ValueError(f"realtime_priority: expected an integer 0..99 (0: off), got {realtime_priority!r}")
        self.realtime = RealtimeReport(realtime_priority)  # what runs at real-time priority
        self.sim, self._observers = sim, observers
        self._observer = None
        self._seen = None
        params = params or Params()
        self.dt = float(dt)
        self.time_scale = float(time_scale)
        self.command_timeout = float(command_timeout)
        self.limits = limits or Limits()
        self.accel_limit = params.accel_limit
        self.alpha_limit = params.alpha_limit
        self.model = model
        self.n_peds = n_peds
        self._lock = threading.Lock()
        self._commanded = threading.Condition(self._lock)  # notified by command/stop/estop
        self._commands = 0
        self._command_wall = -math.inf  # time.monotonic() of the last command/stop/estop
        self._stepped = threading.Condition(self._lock)  # notified by each step
        self._step_wall = -math.inf  # time.monotonic() of the last step
        self._clock = 0.0
        self._cmd = (0.0, 0.0)
        self._cmd_t = -math.inf
        self._estop: str | None = None
        self._closed = False
        self._ticks = 0
        self.reset(scenario_name, seed, traits)
        self._stop_event = threading.Event()
        self._thread: threading.Thread | None = None
        if autostart:
            self._thread = threading.Thread(target=self._run, name="SimLink", daemon=True)
            self._thread.start()

    # ------------------------------------------------------------ trials

    def reset(self, scenario: str | Scenario | None = None, seed: int | None = None,
              traits=None) -> None:
        """Place robot and pedestrians at the start of a new trial of ``scenario`` (a name,
        a Scenario, or None for the current one), pedestrians inactive, base at rest."""
        seed = getattr(self, "_seed", 0) if seed is None else seed
        trait_rng, noise_rng, scen_rng = trial_streams(seed)
        if scenario is None:
            scenario = self._scenario
        if isinstance(scenario, str):
            scenario = make_scenario(scenario, scen_rng, n_peds=self.n_peds
                                     if scenario == "crowd" else None)
        elif not isinstance(scenario, Scenario):
            raise ValueError(f"scenario: expected a name or a Scenario, got {scenario!r}")
        world = make_world(scenario, traits, trait_rng, self.model, peds_active=False)
        observer = None if self._observers is None else self._observers(scenario, seed, self.dt)
        with self._lock:
            self._scenario, self._seed, self._rng = scenario, seed, noise_rng
            self._world = world
            self._cmd, self._cmd_t = (0.0, 0.0), -math.inf
            self._observer, self._seen = observer, None

    def set_pedestrians_active(self, active: bool) -> None:
        """Let the pedestrians walk (the trial starts; their start times count from now)."""
        with self._lock:
            w = self._world
            self._world = dataclasses.replace(
                w, peds_active=bool(active), t=0.0 if active and not w.peds_active else w.t)

    @property
    def scenario(self) -> Scenario:
        return self._scenario

    @property
    def world(self) -> World:
        """The current world (an immutable snapshot)."""
        with self._lock:
            return self._world

    def now(self) -> float:
        """The link's simulated monotonic clock [s]."""
        with self._lock:
            return self._clock

    # ------------------------------------------------------------ RobotLink

    def observe(self) -> Observation:
        with self._lock:
            w, t, seen = self._world, self._clock, self._seen
        pos, vel = w.ped_pos.copy(), w.ped_vel.copy()
        if self._observer is None:
            return Observation(t=t, robot=w.robot, ped_pos=pos, ped_vel=vel,
                               ped_ids=np.arange(len(pos)), walls=w.walls.copy(),
                               goal=w.goal.copy(), stamp_odom=t, stamp_peds=t, stamp_walls=t,
                               truth_ped_pos=pos.copy(), truth_ped_vel=vel.copy())
        if seen is None:  # no step since the reset: nothing sensed yet
            seen_pos, seen_vel, walls, stamp = np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2, 2)), t
        else:
            seen_pos, seen_vel, walls, stamp = seen.ped_pos, seen.ped_vel, seen.walls, seen.stamp
        # Stamps: perception's newest frame ages as on the robot, but the simulated sensors
        # never fail, so the link's health reports them fresh (age 0).
        return Observation(t=t, robot=w.robot, ped_pos=seen_pos, ped_vel=seen_vel,
                           ped_ids=np.arange(len(seen_pos)), walls=walls, goal=w.goal.copy(),
                           stamp_odom=t, stamp_peds=min(stamp, t) if math.isfinite(stamp) else t,
                           stamp_walls=t, truth_ped_pos=pos, truth_ped_vel=vel)

    def command(self, v: float, omega: float) -> None:
        """Set the base's target velocity (clamped; NaN/inf become zero)."""
        v, omega = clamp_command(v, omega, self.limits)
        with self._lock:
            if self._closed:
                return
            self._cmd, self._cmd_t = (v, omega), self._clock
            self._commanded_locked()

    def stop(self) -> None:
        """Zero command now (the base then brakes at its deceleration limit)."""
        with self._lock:
            self._cmd, self._cmd_t = (0.0, 0.0), self._clock
            self._commanded_locked()

    def estop(self, reason: str = "console") -> None:
        """Latch a zero command, like the base's own E-STOP button."""
        with self._lock:
            self._estop = self._estop or f"e-stop ({reason})"
            self._cmd, self._cmd_t = (0.0, 0.0), self._clock
            self._commanded_locked()

    def _driven_locked(self) -> bool:
        """A driver commanded within ``LOCK_GRACE``: steps and ticks go in lockstep."""
        return time.monotonic() - self._command_wall <= LOCK_GRACE

    def _commanded_locked(self) -> None:
        self._commands += 1
        self._command_wall = time.monotonic()
        self._commanded.notify_all()

    def clear_estop(self) -> bool:
        with self._lock:
            self._estop = None
        return True

    def reset_perception(self) -> None:
        """With ideal sensing nothing to forget: the observations are the ground truth,
        recomputed every ``observe()``. With perception its tracks and wall map go."""
        with self._lock:
            if self._observer is not None:
                self._observer.perception.reset()
                self._seen = None

    def health(self) -> Health:
        with self._lock:
            reasons = tuple(r for r in ("link closed" if self._closed else None, self._estop) if r)
            return Health(ok=not reasons, link_up=not self._closed, estop=self._estop is not None,
                          odom_age=0.0, perception_age=0.0, reasons=reasons, estop_reason=self._estop)

    def close(self) -> None:
        """Stop the thread (idempotent); the world stays readable."""
        with self._lock:
            self._closed = True
            self._cmd = (0.0, 0.0)
            self._commanded.notify_all()
            self._stepped.notify_all()
        if self._thread is not None:
            self._stop_event.set()
            if self._thread is not threading.current_thread():
                self._thread.join(timeout=2.0)

    def __enter__(self) -> SimLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------ simulation

    def step(self, n: int = 1) -> None:
        """Advance ``n`` ticks now (manual stepping, e.g. with ``autostart=False``)."""
        for _ in range(int(n)):
            with self._lock:
                self._tick_locked()

    @property
    def ticks(self) -> int:
        """Ticks simulated since construction."""
        return self._ticks

    def _tick_locked(self) -> None:
        dt = self.dt
        w = self._world
        fresh = self._clock - self._cmd_t <= self.command_timeout + 1e-9
        target_v, target_w = self._cmd if fresh and self._estop is None else (0.0, 0.0)
        v, omega = w.robot.v, w.robot.omega
        if self.sim.base is not None:
            v, omega = self.sim.base.step(v, omega, target_v, target_w, dt)
        else:
            dv, dw = self.accel_limit * dt, self.alpha_limit * dt
            v += min(max(target_v - v, -dv), dv)
            omega += min(max(target_w - omega, -dw), dw)
        self._world = w = world_step(w, v, omega, dt, self._rng)
        self._clock = round(self._clock + dt, 12)
        if self._observer is not None:
            r = w.robot
            pose = (r.x, r.y, r.theta)
            self._seen = self._observer.observe(Truth(self._clock, pose, w.ped_pos, w.ped_vel,
                                                      w.walls, pose))
        self._ticks += 1
        self._step_wall = time.monotonic()
        self._stepped.notify_all()

    def wait_for_odometry(self, newer_than: float, timeout: float) -> float:
        """Block until a step after ``newer_than`` [s, time.monotonic] or ``timeout`` [s];
        the newest step's wall time (-inf: none yet). The control loop ticks on it. While
        driven the wait runs to ``LOCK_GRACE`` whatever ``timeout``: the next step follows
        the driver's command, so a tick without one would only repeat the last state."""
        with self._lock:
            if self._driven_locked():
                timeout = max(timeout, LOCK_GRACE)
            self._stepped.wait_for(lambda: self._step_wall > newer_than or self._closed, timeout)
            return self._step_wall

    def promote_thread(self, name: str | None = None) -> str | None:
        """Put the calling thread on ``realtime_priority`` (SCHED_FIFO); None if done or off,
        else why not (also in ``realtime``)."""
        return promote_current(self.realtime.priority, self.realtime, name)

    def _run(self) -> None:
        self.promote_thread()
        period = self.dt / self.time_scale
        deadline = time.monotonic()
        while not self._stop_event.is_set():
            with self._lock:
                if self._closed:
                    return
                self._tick_locked()
                stepped = self._commands
            deadline += period
            delay = deadline - time.monotonic()
            if delay > 0:
                self._stop_event.wait(delay)
            with self._lock:  # driven: the next step waits for the driver's next command
                if self._driven_locked():
                    self._commanded.wait_for(lambda s=stepped: self._commands != s or self._closed, LOCK_GRACE)
            if deadline - time.monotonic() < -_MAX_LAG:
                deadline = time.monotonic()  # overloaded: run slower rather than burst
