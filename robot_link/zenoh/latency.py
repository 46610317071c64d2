"""Sensor-to-command latency, per command: how old the odometry behind each cmd_vel was.

Two figures per command, over the last ``window`` commands: from the odometry sample's
time - its header stamp mapped onto this machine's monotonic clock by ``ClockMap``, so
without the smallest transport delay seen, and exact up to that whatever the two clocks
read - and from its arrival here, to the moment the cmd_vel was published. Only a command
computed from an observation counts (``observed`` then ``commanded``): a zero sent by a
watchdog or a cancel is not a sensor-to-command path.

``stamp_lags`` keeps the raw difference too (publish time minus header stamp), which is
the latency once the clocks' offset is added back: the bench does so, its emulated robot
stamping with this machine's clock plus a known epoch offset.
"""

from __future__ import annotations

import collections
import math
import threading

import numpy as np

from robot_link.perception.pose_history import ClockMap


class LatencyWindow:
    """Thread-safe; times in seconds on the monotonic clock, figures out in milliseconds."""

    def __init__(self, window: int = 500) -> None:
        self.window = window
        self._lock = threading.Lock()
        self._clock = ClockMap()
        self._observed = (-math.inf, -math.inf, -math.inf)  # sample time, arrival, header stamp
        self._values: collections.deque = collections.deque(maxlen=window)

    def odom(self, header: float, arrival: float) -> None:
        """An odometry sample stamped ``header`` (the robot's clock) arrived at ``arrival``."""
        with self._lock:
            self._clock.add(header, arrival)

    def observed(self, header: float, arrival: float) -> None:
        """The next command will be computed from this odometry sample."""
        with self._lock:
            self._observed = (self._clock.to_local(header, arrival), arrival, header)

    def commanded(self, published: float) -> None:
        """A command computed from the observed sample went out at ``published``."""
        with self._lock:
            sample, arrival, header = self._observed
            self._observed = (-math.inf, -math.inf, -math.inf)
            if math.isfinite(sample):
                self._values.append((published - sample, published - arrival, published - header, published))

    def summary(self, since: float = -math.inf) -> dict:
        """``latency_n`` commands behind ``sample_to_cmd_p50_ms`` / ``_p99_ms`` and
        ``arrival_to_cmd_p50_ms`` / ``_p99_ms`` (no percentiles before the first), of those
        in the window published at ``since`` or later (on the clock of the times given, [s]; a
        preflight leaves out its warm-up so)."""
        with self._lock:
            values = [v[:2] for v in self._values if v[3] >= since]
        if not values:
            return {"latency_n": 0}
        p = np.percentile(np.array(values) * 1e3, [50, 99], axis=0)
        return {"latency_n": len(values), "sample_to_cmd_p50_ms": float(p[0, 0]),
                "sample_to_cmd_p99_ms": float(p[1, 0]), "arrival_to_cmd_p50_ms": float(p[0, 1]),
                "arrival_to_cmd_p99_ms": float(p[1, 1])}

    def stamp_lags(self) -> np.ndarray:
        """Publish time minus the header stamp [s] of each command in the window, oldest first:
        the sample-to-command latency minus the offset of the robot's clock from this one."""
        with self._lock:
            return np.array([lag for _, _, lag, _ in self._values])
