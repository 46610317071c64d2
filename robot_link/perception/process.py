"""Perception in a process of its own, so lidar work never holds the link's GIL.

``ProcessRunner`` (the parent side, in the link's process) copies payloads into a pipe and
gets back, after each frame, a ``Snapshot`` of the tracks and walls, which it extrapolates
to the query time with each track's velocity (the tracker's own constant-velocity
prediction). Tracks therefore die (``t_death``) and synchronized camera frames flush
(``camera_sync``) at frame times rather than at query times: at most one frame period
(~33 ms) later than in a ``ThreadRunner``.

``child_main`` is the child: ``python -m robot_link.perception.child R W NICE``, a fresh
interpreter (no inherited zenoh threads; unlike multiprocessing's spawn it never
re-imports the caller's main script). Messages, in order, parent -> child: the parent's
``sys.path``, the pickled ``(perception, lidar_mount)``, then ``("odom", samples)``,
``("frame", source, payload, arrived)``, ``("reset", epoch)``, ``("close",)``; child ->
parent: ``("ready",)`` once its imports are done and perception is loaded,
``("result", epoch, outcome, snapshot)`` per frame, ``("reset", epoch, error)`` per reset,
``("fault", message)`` when handling a message raised. Two pipes carry them,
so the child sees EOF and exits when the parent dies, however it dies.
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
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection

import numpy as np

from robot_link.perception.api import Perception
from robot_link.perception.ingest import Outcome, SensorIngest
from robot_link.perception.runner import PROCESS, Report, offer
from robot_link.realtime import promote

NICE = 5  # the child's default niceness increment: perception can lag a frame, a command cannot
RESET_TIMEOUT = 2.0  # [s] for a running child to confirm a reset
# [s] from the child's launch until it is ready; its imports alone take seconds on a loaded
# machine, and a reset sent meanwhile waits for them rather than failing. (The console's arm
# cannot send one that early: the link is not healthy before perception's first results.)
STARTUP_TIMEOUT = 30.0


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
    except Exception as exc:  # raised by the parent's query, as a ThreadRunner's query would
        return Snapshot(t, error=f"{type(exc).__name__}: {exc}"[:200])


def _error(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"[:200]


class ProcessRunner:
    """Perception in a child process; ``perception`` is pickled into it, which owns it from
    then on. Implements ``robot_link.perception.runner.PerceptionRunner``."""

    def __init__(self, perception: Perception, lidar_mount, report: Report, queue_len: int = 12,
                 clock: Callable[[], float] = time.monotonic, nice: int = NICE) -> None:
        try:
            state = pickle.dumps((perception, lidar_mount))
        except Exception as exc:
            raise ValueError(f"perception: cannot be pickled into the perception process ({exc}); "
                             "use robot.toml [perception] process = false") from exc
        self._report = report
        self._clock = clock
        self._launched = time.monotonic()  # the startup deadline is real time, as the waits are
        self.process, self._send_conn, self._recv_conn = _start_child(state, nice)
        self._ready = False  # the child said it is loaded
        self._cv = threading.Condition()
        self._odom: collections.deque = collections.deque(maxlen=256)  # > 2 s of 50 Hz odometry
        self._frames: collections.deque = collections.deque(maxlen=queue_len)
        self._control: collections.deque = collections.deque()
        self._epoch = 0  # bumped by reset(): snapshots from before it are ignored
        self._reset_done: tuple[int, str] = (0, "")  # the last reset the child confirmed, its error
        self._snapshot = Snapshot()
        self._closing = False
        self._dead = False
        self.dropped = 0
        self._threads = [threading.Thread(target=self._send_loop, name="perception-send", daemon=True),
                         threading.Thread(target=self._receive_loop, name="perception-receive", daemon=True)]
        for th in self._threads:
            th.start()

    def promote(self, priority: int) -> str | None:
        """The child's main thread and this side's pipe threads (frames in, snapshots out) at
        SCHED_FIFO ``priority``; None if done (or 0: off), else why not. The child's own
        threads (numpy's) stay ordinary (SCHED_RESET_ON_FORK)."""
        reason = promote(priority, self.process.pid)
        if reason is None:
            for th in self._threads:
                if th.native_id is not None:
                    promote(priority, th.native_id)
        return reason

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
            self.dropped += offer(self._frames, (source, payload, arrived))
            self._cv.notify_all()

    def reset(self) -> None:
        """Forget at once (queries return nothing from now on), and wait for the child to
        confirm; RuntimeError with the reason if it is not up ``STARTUP_TIMEOUT`` after its
        launch or does not confirm within ``RESET_TIMEOUT``."""
        with self._cv:
            self._epoch += 1
            epoch = self._epoch
            self._frames.clear()  # frames from before the reset
            self._control.append(("reset", epoch))
            self._snapshot = Snapshot()
            self._cv.notify_all()
            ready = self._cv.wait_for(lambda: self._ready or self._dead,
                                      max(0.0, self._launched + STARTUP_TIMEOUT - time.monotonic()))
            done = ready and self._cv.wait_for(lambda: self._reset_done[0] >= epoch or self._dead, RESET_TIMEOUT)
            confirmed, error = self._reset_done
        if confirmed >= epoch and not error:
            return
        reason = error if confirmed >= epoch else "the perception process is not running" if self._dead \
            else f"the perception process is still starting, {time.monotonic() - self._launched:.1f} s after launch" \
            if not ready else f"no answer from the perception process in {RESET_TIMEOUT:g} s" if not done \
            else "unknown"
        raise RuntimeError(f"perception reset failed ({reason})")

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
        reason = None
        while reason is None:
            try:
                message = self._recv_conn.recv()
            except (EOFError, OSError):
                break
            try:
                self._handle(message)
            except Exception as exc:  # never silently: a dead receiver would freeze the snapshot
                reason = f"perception results unreadable ({_error(exc)})"
        with self._cv:
            self._dead = True
            self._cv.notify_all()
        if self._closing:
            return
        if reason is None:
            try:
                code = self.process.wait(timeout=0.5)
            except subprocess.TimeoutExpired:
                code = "none yet: it closed its pipe"
            reason = f"perception process exited (exit code {code})"
        self._report(Outcome(PROCESS, self._clock(), "fault", reason))

    def _handle(self, message) -> None:
        kind = message[0]
        if kind == "result":
            _, epoch, outcome, snapshot = message
            with self._cv:
                if epoch == self._epoch:
                    self._snapshot = snapshot
            self._report(outcome)  # whatever the epoch: the sensor is alive
        elif kind == "ready":
            with self._cv:
                self._ready = True
                self._cv.notify_all()
        elif kind == "reset":
            _, epoch, error = message
            with self._cv:
                self._reset_done = (epoch, error)
                self._cv.notify_all()
        elif kind == "fault":
            self._report(Outcome(PROCESS, self._clock(), "fault", message[1]))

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
            self._cv.notify_all()
        try:
            self.process.wait(timeout=3.0)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(timeout=1.0)
        for th in self._threads:
            th.join(timeout=1.0)
        self._send_conn.close()
        self._recv_conn.close()


def _start_child(state: bytes, nice: int) -> tuple[subprocess.Popen, Connection, Connection]:
    """The child with its two pipes, the path and ``state`` sent; RuntimeError if it cannot start."""
    to_child_r, to_child_w = os.pipe()
    from_child_r, from_child_w = os.pipe()
    # robot_link must be importable before the child has our sys.path, installed or not.
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, (root, os.environ.get("PYTHONPATH")))))
    try:
        process = subprocess.Popen(
            [sys.executable, "-m", "robot_link.perception.child", str(to_child_r), str(from_child_w), str(nice)],
            pass_fds=(to_child_r, from_child_w), env=env,
            # Its own process group: a terminal's Ctrl-C (SIGINT to the foreground group) never
            # reaches it, not even while the interpreter starts, before child.py can ignore it;
            # the parent decides when perception stops.
            process_group=0)
    except OSError:
        for fd in (to_child_w, from_child_r):
            os.close(fd)
        raise
    finally:
        os.close(to_child_r)  # the child's ends live in the child only: its exit is our EOF
        os.close(from_child_w)
    send, recv = Connection(to_child_w, readable=False), Connection(from_child_r, writable=False)
    try:
        # The path first, so the child can import whatever the pickled perception refers to.
        send.send(list(sys.path))
        send.send_bytes(state)
    except OSError as exc:
        send.close()
        recv.close()
        process.kill()
        code = process.wait(timeout=5.0)
        raise RuntimeError(f"perception process failed to start (exit code {code}): {exc}") from exc
    return process, send, recv


def child_main(read_fd: int, write_fd: int, nice: int = NICE) -> None:
    """The perception process: messages in order from the parent, a snapshot out per frame."""
    # Ctrl-C reaches the whole process group; the parent decides when perception stops.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.nice(nice)
    inbox, outbox = Connection(read_fd, writable=False), Connection(write_fd, readable=False)
    try:
        sys.path[:] = inbox.recv()
        perception, lidar_mount = pickle.loads(inbox.recv_bytes())
        outbox.send(("ready",))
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
                epoch, error = message[1], ""
                try:
                    perception.reset()
                except Exception as exc:  # the arm fails with it; perception keeps running
                    error = _error(exc)
                outbox.send(("reset", epoch, error))
            elif kind == "close":
                return
        except OSError:
            return  # the parent is gone
        except Exception as exc:  # a bug here must reach the link as a fault, not end perception
            try:
                outbox.send(("fault", f"perception process: {kind}: {_error(exc)}"))
            except OSError:
                return
