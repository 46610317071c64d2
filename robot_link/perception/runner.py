"""Where perception runs: in a thread of the link's process, or in a process of its own.

A lidar sweep keeps the Python interpreter busy for ~5-10 ms (decode, RANSAC, clusters);
in the link's process that time holds the GIL against the odometry callback and the
control tick, and the sensor-to-command latency's p99 grows by about as much. So the
console runs perception in a child process (``robot_link.perception.process``, robot.toml
``[perception] process = true``). ``ThreadRunner`` here is the in-process variant, for
perception objects that must stay in this process (tests that inspect or break them).

Both take the same inputs (odometry samples; sensor payloads with their arrival time)
and report each payload's ``Outcome`` through ``report`` (called from a runner thread,
never with a runner lock held). A runner that stops working (its thread or process
dies) is reported as a fault of source ``"process"``: the link's watchdog then stops
the robot.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np

from robot_link.perception.api import Perception
from robot_link.perception.ingest import Outcome, SensorIngest

PROCESS = "process"  # the source name of a runner's own faults

Report = Callable[[Outcome], None]

log = logging.getLogger("pedsafe.perception")


def offer(queue: collections.deque, item) -> bool:
    """Append to a bounded queue; True if that dropped the oldest item (perception behind)."""
    full = len(queue) == queue.maxlen
    queue.append(item)
    return full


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

    def reset(self) -> None:
        """Forget tracks and walls; raises if perception could not (the arm then fails)."""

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
            self.dropped += offer(self._queue, (source, payload, arrived))
            self._cv.notify()

    def _run(self) -> None:
        try:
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
        except Exception as exc:  # never silently: the link sees the fault and stops the robot
            log.exception("perception worker died")
            self._report(Outcome(PROCESS, time.monotonic(), "fault",
                                 f"perception worker died ({type(exc).__name__}: {exc})"[:200]))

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


