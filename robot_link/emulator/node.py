"""The emulator on zenoh: ``EmulatorCore`` (robot_link.emulator.core) ticking in real time.

``Emulator`` opens the robot's side of the session (a router listening where the link
connects, multicast scouting off), publishes what the core produces on the keys it
computes, feeds it cmd_vel, and answers the control keys under ``pedsafe/emulator/``;
``control()`` is the client side of those keys (tests, tools).

Two threads, as the robot's base and its sensors are separate devices: the base's
(``pedsafe-emulator``: odometry and scout_status at the tick's deadline, then the world's
step) and the sensors' (``pedsafe-emulator-sensors``: renders each step's cameras and
lidar and publishes frames when due), so a slow lidar scan never delays an odometry
sample. With ``realtime`` the base's thread, cmd_vel and zenoh's threads run at that
SCHED_FIFO priority and the sensors as an ordinary thread: rendering lidar scans in real
time would preempt the link it is measured on.
"""

from __future__ import annotations

import collections
import json
import logging
import threading
import time

import numpy as np
import zenoh

from robot_link.config import LinkConfig, load_config
from robot_link.emulator.core import CONTROL_PREFIX, EmulatorCore, EmulatorParams
from robot_link.emulator.presence import ALIVE_KEY
from robot_link.realtime import RealtimeReport, promote_current, promote_named

log = logging.getLogger("pedsafe.emulator")


def emulator_config(config: LinkConfig | None = None, listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",),
                    mode: str = "router", zenoh_config_file: str | None = None) -> LinkConfig:
    """robot.toml with the emulator's side of the session: ``mode`` listening on ``listen``
    (a zenoh JSON5 file instead, if given), connecting nowhere, multicast scouting off."""
    cfg = config if config is not None else load_config()
    if zenoh_config_file:
        return cfg.with_zenoh_file(zenoh_config_file)
    return cfg.with_zenoh(mode=mode, listen=tuple(listen), connect=(), multicast_scouting=False, config_file="")


class Emulator:
    """``EmulatorCore`` on a zenoh session, ticking in real time on its own thread.

    ``config`` is robot.toml as the link uses it (topics, namespace, key format, camera
    and lidar extrinsics); the session comes from ``emulator_config``. ``close()`` (or
    the context manager) stops the thread and closes the session.
    """

    def __init__(self, config: LinkConfig | None = None, *, scenario: str = "facing", seed: int = 0,
                 listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",), mode: str = "router",
                 zenoh_config_file: str | None = None, params: EmulatorParams = EmulatorParams(),
                 start_on: str = "motion", realtime: int = 0) -> None:
        from robot_link.zenoh.session import open_session  # one place builds zenoh configs

        base_cfg = config if config is not None else load_config()
        self._clock = time.monotonic
        self.core = EmulatorCore(base_cfg, scenario, seed, params, start_on,
                                 epoch_offset=time.time() - time.monotonic())
        self._lock = threading.Lock()  # the base and the world: step, advance, cmd_vel, control queries
        self._stepped = threading.Event()  # a step is queued for the sensors
        self._stop = threading.Event()
        self.realtime = RealtimeReport(realtime)
        self._cmd_promoted = False
        self._timing: collections.deque = collections.deque(maxlen=3000)  # (tick start, thread CPU, odom out)
        self.session = open_session(emulator_config(base_cfg, tuple(listen), mode, zenoh_config_file))
        try:
            fast = {"express": True, "priority": zenoh.Priority.REAL_TIME}
            self._pubs = {key: self.session.declare_publisher(key, **(fast if name in ("odom", "scout_status") else {}))
                          for name, key in self.core.keys.items()}
            self._sub = self.session.declare_subscriber(self.core.cmd_key, self._on_cmd)
            # Announces "this robot is emulated": ZenohLink.simulated (robot_link.emulator.presence).
            self._alive = self.session.liveliness().declare_token(ALIVE_KEY)
            self._queryables = [self.session.declare_queryable(f"{CONTROL_PREFIX}/{name}",
                                                               self._control(fn))
                                for name, fn in (("reset", self._q_reset), ("start", self._q_start),
                                                 ("estop", self._q_estop), ("state", self._q_state),
                                                 ("truth", self._q_truth))]
        except Exception:
            self.session.close()
            raise
        promote_named(realtime, report=self.realtime)
        self._thread = threading.Thread(target=self._run, name="pedsafe-emulator", daemon=True)
        self._sensors = threading.Thread(target=self._run_sensors, name="pedsafe-emulator-sensors", daemon=True)
        self._sensors.start()
        self._thread.start()

    # ------------------------------------------------------------------ zenoh callbacks
    def _on_cmd(self, sample) -> None:
        payload, now = sample.payload.to_bytes(), self._clock()
        if not self._cmd_promoted:
            self._cmd_promoted = True
            promote_current(self.realtime.priority, self.realtime, "cmd_vel callback")
        with self._lock:
            self.core.command(payload, now)

    def _control(self, fn):
        """A query handler running ``fn`` under the world's lock (never the sensors': a reset
        reaches them through the core's queue, so it never waits for a lidar scan)."""
        def handler(query) -> None:
            try:
                raw = query.payload.to_bytes() if query.payload is not None else b""
                args = json.loads(raw) if raw.strip() else {}
                if not isinstance(args, dict):
                    raise ValueError("payload: expected a JSON object")
                with self._lock:
                    out = fn(**args)
                query.reply(query.key_expr, json.dumps(out))
            except Exception as exc:  # a bad request must not kill the robot
                query.reply_err(json.dumps({"error": f"{type(exc).__name__}: {exc}"}))
        return handler

    def _q_reset(self, scenario: str | None = None, seed: int | None = None) -> dict:
        return self.core.reset(scenario, seed)

    def _q_start(self) -> dict:
        self.core.start_pedestrians()
        return {"ok": True}

    def _q_estop(self, on: bool = True) -> dict:
        if not isinstance(on, bool):
            raise ValueError(f"on: expected true/false, got {on!r}")
        self.core.set_estop(on)
        return {"estop": self.core.estop}

    def _q_state(self) -> dict:
        return {**self.core.summary(), "epoch_offset": self.core.epoch_offset,
                "cmd_latency": self.core.latencies()[-1000:],
                "cmd_sample_latency": self.core.latencies("sample")[-1000:], "loop": self.loop_stats()}

    def loop_stats(self) -> dict:
        """The base's tick loop over its last 3000 ticks [ms]: period p50/p99/max, CPU time per
        tick p50/p99 (the thread's, so neither time spent descheduled nor the sensors' rendering
        counts) and the odometry's delay from its sample time to the wire p50/p99 (the base's
        step in between; the world moves after)."""
        a = np.array(self._timing, dtype=float).reshape(-1, 3)
        if len(a) < 3:
            return {}
        period, cpu, out = np.diff(a[:, 0]) * 1e3, np.diff(a[:, 1]) * 1e3, a[:, 2] * 1e3
        return {"period_p50_ms": float(np.percentile(period, 50)), "period_p99_ms": float(np.percentile(period, 99)),
                "period_max_ms": float(period.max()), "cpu_p50_ms": float(np.percentile(cpu, 50)),
                "cpu_p99_ms": float(np.percentile(cpu, 99)), "odom_out_p50_ms": float(np.percentile(out, 50)),
                "odom_out_p99_ms": float(np.percentile(out, 99)), "ticks": len(a)}

    def _q_truth(self) -> dict:
        return self.core.truth()

    # ------------------------------------------------------------------ the loop
    def _run(self) -> None:
        """The base: its step and odometry, then the world's step, per tick, on the tick's deadline."""
        promote_current(self.realtime.priority, self.realtime)
        period = self.core.params.dt
        deadline = self._clock()
        while not self._stop.is_set():
            now = self._clock()
            cpu = time.thread_time()
            try:
                with self._lock:
                    out = self.core.step(now)
                try:
                    self._put(out)  # the odometry on the wire before the world moves
                finally:  # (the world follows the base even if a put failed)
                    sent = self._clock()
                    with self._lock:
                        self.core.advance()
                self._timing.append((now, cpu, sent - now))
                self._stepped.set()
            except zenoh.ZError:
                if self.session.is_closed():
                    return
                log.exception("emulator publish failed")
            deadline += period
            delay = deadline - self._clock()
            if delay > 0:
                self._stop.wait(delay)
            elif delay < -0.1:
                deadline = self._clock()  # overloaded: run slower rather than burst

    def _run_sensors(self) -> None:
        """The sensors: after each step, its frames rendered and those due published."""
        while not self._stop.is_set():
            if not self._stepped.wait(0.1):
                continue
            self._stepped.clear()
            try:
                out = self.core.sense(self._clock())
                self._put(out)
            except zenoh.ZError:
                if self.session.is_closed():
                    return
                log.exception("emulator publish failed")
            except Exception:  # a sensor that fails drops its frames, as a real one would, not the others
                self.core.counters["sense_errors"] += 1
                if self.core.counters["sense_errors"] % 500 == 1:
                    log.exception("emulator sensors failed (%d times)", self.core.counters["sense_errors"])

    def _put(self, out: list[tuple[str, bytes]]) -> None:
        for key, payload in out:
            self._pubs[key].put(payload)
            if key == self.core.keys["odom"]:
                with self._lock:
                    self.core.odom_published(self._clock())

    def close(self) -> None:
        """Stop ticking and close the session (idempotent)."""
        self._stop.set()
        for thread in (self._thread, self._sensors):
            if thread.is_alive() and thread is not threading.current_thread():
                thread.join(timeout=2.0)
        if not self.session.is_closed():
            self.session.close()

    def __enter__(self) -> Emulator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def control(session: zenoh.Session, name: str, timeout: float = 5.0, **args) -> dict:
    """Query the emulator's control key ``name`` (reset, start, estop, state, truth) with
    keyword ``args`` as its JSON payload; the JSON reply, RuntimeError on its error."""
    payload = json.dumps(args) if args else None
    for reply in session.get(f"{CONTROL_PREFIX}/{name}", payload=payload, timeout=timeout):
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_bytes())
        raise RuntimeError(f"emulator {name}: {reply.err.payload.to_string()}")
    raise TimeoutError(f"emulator {name}: no reply within {timeout} s (is `pedsafe emulate` running?)")
