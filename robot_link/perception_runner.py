"""Where perception runs: in a thread of the link's process, or in a process of its own.

A lidar sweep keeps the Python interpreter busy for ~5-10 ms (decode, RANSAC, clusters);
in the link's process that time holds the GIL against the odometry callback and the
control tick, and the sensor-to-command latency's p99 grows by about as much. So the
console runs perception in a child process (``ProcessRunner``, robot.toml
``[perception] process = true``): the link's process only copies payloads into a pipe,
and gets back, after each frame, a snapshot of the tracks and walls that it extrapolates
to the query time with each track's velocity (the tracker's own constant-velocity
prediction). ``ThreadRunner`` is the in-process variant, for perception objects that must
stay in this process (tests that inspect or break them).

Both take the same inputs (odometry samples; sensor payloads with their arrival time)
and report each payload's ``Outcome`` through ``report`` (called from a runner thread,
never with a runner lock held). A dead perception process is reported as a fault of
source ``"process"``: the link's watchdog then stops the robot.
"""

from __future__ import annotations

import collections
import math
import os
import pickle
import signal
import subprocess
import sys
import threading
import time
from multiprocessing.connection import Connection
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from robot_link.perception_api import Perception
from robot_link.sensor_ingest import Outcome, SensorIngest

PROCESS = "process"  # the source name of the perception process's own faults
NICE = 5  # the perception process's niceness increment (lower CPU priority than the link's)

Report = Callable[[Outcome], None]


class PerceptionRunner(Protocol):
    """What ZenohLink needs from wherever perception runs; ``dropped`` counts payloads
    dropped because perception fell behind (the oldest go first)."""

    dropped: int

    @property
    def alive(self) -> bool:
        """Whether perception still runs (its thread or process)."""

    def odom(self, header: float, arrival: float, x: float, y: float, theta: float) -> None: ...

    def submit(self, source: str, payload: bytes, arrived: float) -> None: ...

    def pedestrians(self, now: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]: ...

    def walls(self, now: float) -> tuple[np.ndarray, float]: ...

    def reset(self) -> None: ...

    def close(self) -> None: ...


class ThreadRunner:
    """Perception in a worker thread here; ``queue_len`` payloads wait at most."""

    def __init__(self, perception: Perception, lidar_mount, report: Report, queue_len: int = 12) -> None:
        self._perception = perception
        self._perception_lock = threading.Lock()
        self._ingest = SensorIngest(perception, lidar_mount, history_lock=threading.Lock())
        self._report = report
        self._cv = threading.Condition()
        self._queue: collections.deque = collections.deque(maxlen=queue_len)
        self._stop = False
        self.dropped = 0
        self._thread = threading.Thread(target=self._run, name="perception-worker", daemon=True)
        self._thread.start()

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def odom(self, header: float, arrival: float, x: float, y: float, theta: float) -> None:
        self._ingest.odom(header, arrival, x, y, theta)

    def submit(self, source: str, payload: bytes, arrived: float) -> None:
        with self._cv:
            if len(self._queue) == self._queue.maxlen:
                self.dropped += 1
            self._queue.append((source, payload, arrived))
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._queue and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                item = self._queue.popleft()
            with self._perception_lock:
                outcome = self._ingest.frame(*item)
            self._report(outcome)

    def pedestrians(self, now: float):
        with self._perception_lock:
            return self._perception.pedestrians(now)

    def walls(self, now: float):
        with self._perception_lock:
            return self._perception.walls(now)

    def reset(self) -> None:
        with self._cv:
            self._queue.clear()  # frames from before the reset
        with self._perception_lock:
            self._perception.reset()

    def close(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        self._thread.join(timeout=2.0)


@dataclass(frozen=True)
class Snapshot:
    """Perception's outputs at time ``t`` [s] (monotonic), or the ``error`` querying it raised."""

    t: float = -math.inf
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    pos: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    vel: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    t_peds: float = -math.inf
    walls: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 2)))
    t_walls: float = -math.inf
    error: str = ""


def take_snapshot(perception: Perception, t: float) -> Snapshot:
    try:
        ids, pos, vel, t_peds = perception.pedestrians(t)
        walls, t_walls = perception.walls(t)
        return Snapshot(t, np.asarray(ids), np.asarray(pos, dtype=float), np.asarray(vel, dtype=float),
                        float(t_peds), np.asarray(walls, dtype=float), float(t_walls))
    except Exception as exc:  # reported by the parent's query, as the thread runner would raise it
        return Snapshot(t, error=f"{type(exc).__name__}: {exc}"[:200])


class ProcessRunner:
    """Perception in a child process: ``python -m robot_link.perception_child`` (a fresh
    interpreter: no inherited zenoh threads, and unlike multiprocessing's spawn it never
    re-imports the caller's main script). ``perception`` is pickled into the child, which
    owns it from then on; two pipes carry the messages, so the child sees EOF and exits
    when this process dies, however it dies."""

    def __init__(self, perception: Perception, lidar_mount, report: Report, queue_len: int = 12,
                 clock: Callable[[], float] = time.monotonic) -> None:
        try:
            state = pickle.dumps((perception, lidar_mount))
        except Exception as exc:
            raise ValueError(f"perception: cannot be pickled into the perception process ({exc}); "
                             "use robot.toml [perception] process = false") from exc
        to_child_r, to_child_w = os.pipe()
        from_child_r, from_child_w = os.pipe()
        # robot_link must be importable before the child has our sys.path, installed or not.
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, (root, os.environ.get("PYTHONPATH")))))
        try:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "robot_link.perception_child", str(to_child_r), str(from_child_w)],
                pass_fds=(to_child_r, from_child_w), env=env)
        finally:
            os.close(to_child_r)  # the child's ends live in the child only: its exit is our EOF
            os.close(from_child_w)
        self._send_conn = Connection(to_child_w, readable=False)
        self._recv_conn = Connection(from_child_r, writable=False)
        # The path first, so the child can import whatever the pickled perception refers to.
        self._send_conn.send(list(sys.path))
        self._send_conn.send_bytes(state)
        self._report = report
        self._clock = clock
        self._cv = threading.Condition()
        self._odom: collections.deque = collections.deque(maxlen=256)  # > 2 s of 50 Hz odometry
        self._frames: collections.deque = collections.deque(maxlen=queue_len)
        self._control: collections.deque = collections.deque()
        self._epoch = 0  # bumped by reset(): snapshots from before it are ignored
        self._snapshot = Snapshot()
        self._closing = False
        self.dropped = 0
        self._threads = [threading.Thread(target=self._send_loop, name="perception-send", daemon=True),
                         threading.Thread(target=self._receive_loop, name="perception-receive", daemon=True)]
        for th in self._threads:
            th.start()

    @property
    def alive(self) -> bool:
        return self.process.poll() is None and all(th.is_alive() for th in self._threads)

    # -- into the child ---------------------------------------------------------------

    def odom(self, header: float, arrival: float, x: float, y: float, theta: float) -> None:
        # Kept until the next frame goes out (the child needs poses only to place frames):
        # no wake-up and no pipe write per 50 Hz sample in this, the control loop's, process.
        with self._cv:
            self._odom.append((header, arrival, x, y, theta))

    def submit(self, source: str, payload: bytes, arrived: float) -> None:
        with self._cv:
            if len(self._frames) == self._frames.maxlen:
                self.dropped += 1
            self._frames.append((source, payload, arrived))
            self._cv.notify()

    def reset(self) -> None:
        with self._cv:
            self._epoch += 1
            self._frames.clear()  # frames from before the reset
            self._control.append(("reset", self._epoch))
            self._snapshot = Snapshot()
            self._cv.notify()

    def _send_loop(self) -> None:
        while True:
            with self._cv:
                while not (self._frames or self._control):
                    self._cv.wait()
                # Odometry first: the child must have every pose up to a frame's arrival to place it.
                odom, self._odom = list(self._odom), collections.deque(maxlen=self._odom.maxlen)
                control, self._control = list(self._control), collections.deque()
                frame = self._frames.popleft() if self._frames else None
            try:
                if odom:
                    self._send_conn.send(("odom", odom))
                for message in control:
                    self._send_conn.send(message)
                    if message[0] == "close":
                        return
                if frame is not None:
                    self._send_conn.send(("frame", *frame))
            except (OSError, ValueError):  # the child is gone; the receiver reports it
                return

    # -- out of the child -------------------------------------------------------------

    def _receive_loop(self) -> None:
        while True:
            try:
                _, epoch, outcome, snapshot = self._recv_conn.recv()
            except (EOFError, OSError):
                break
            with self._cv:
                if epoch == self._epoch:
                    self._snapshot = snapshot
            if outcome is not None:
                self._report(outcome)
        if not self._closing:
            try:
                code = self.process.wait(timeout=0.5)
            except subprocess.TimeoutExpired:
                code = "none yet: it closed its pipe"
            self._report(Outcome(PROCESS, self._clock(), "fault", f"perception process exited (exit code {code})"))

    def _current(self) -> Snapshot:
        with self._cv:
            snapshot = self._snapshot
        if snapshot.error:
            raise RuntimeError(snapshot.error)
        return snapshot

    def pedestrians(self, now: float):
        """The last snapshot's tracks moved on to ``now`` with their velocities."""
        s = self._current()
        dt = now - s.t if math.isfinite(s.t) else 0.0
        return s.ids.copy(), s.pos + s.vel * dt, s.vel.copy(), s.t_peds

    def walls(self, now: float):
        s = self._current()
        return s.walls.copy(), s.t_walls

    def close(self) -> None:
        with self._cv:
            if self._closing:
                return
            self._closing = True
            self._control.append(("close",))
            self._cv.notify()
        try:
            self.process.wait(timeout=3.0)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(timeout=1.0)
        for th in self._threads:
            th.join(timeout=1.0)
        self._send_conn.close()
        self._recv_conn.close()


def child_main(read_fd: int, write_fd: int) -> None:
    """The perception process: messages in order from the parent, a snapshot out per frame."""
    # Ctrl-C reaches the whole process group; the parent decides when perception stops.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # On a busy machine the control loop must win the CPU: perception can lag a frame, a
    # command cannot.
    os.nice(NICE)
    inbox, outbox = Connection(read_fd, writable=False), Connection(write_fd, readable=False)
    try:
        sys.path[:] = inbox.recv()
        perception, lidar_mount = pickle.loads(inbox.recv_bytes())
    except (EOFError, OSError):
        return
    ingest = SensorIngest(perception, lidar_mount)
    epoch = 0
    while True:
        try:
            message = inbox.recv()
        except (EOFError, OSError):
            return  # the parent is gone
        kind = message[0]
        try:
            if kind == "odom":
                for sample in message[1]:
                    ingest.odom(*sample)
            elif kind == "frame":
                outcome = ingest.frame(*message[1:])
                outbox.send(("result", epoch, outcome, take_snapshot(perception, outcome.arrived)))
            elif kind == "reset":
                perception.reset()
                epoch = message[1]
                outbox.send(("result", epoch, None, Snapshot()))
            elif kind == "close":
                return
        except (BrokenPipeError, OSError):
            return  # the parent is gone
