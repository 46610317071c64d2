"""Recent odometry, to place a sensor frame at its own sample time.

A camera frame is ~30-100 ms old when it arrives; at 2.5 rad/s that is several degrees
of robot rotation.  Odometry and the sensors are stamped by the robot's clock, so a
frame's header stamp is looked up in the odometry stream: the pose is interpolated
there, and the stamp is mapped onto this machine's monotonic clock with the offset
``arrival - header`` of the odometry samples (its minimum over the window, i.e. the
clock offset plus the smallest transport delay).  Pure logic, no locking.
"""

from __future__ import annotations

import collections
import math

import numpy as np


def _wrap(a: float) -> float:
    a = math.remainder(a, 2 * math.pi)
    return math.pi if a == -math.pi else a


class ClockMap:
    """Header stamps (the robot's clock) onto this machine's monotonic clock: ``local =
    header + min(arrival - header)`` over the last ``window`` seconds of arrivals, i.e.
    the clock offset plus the smallest transport delay seen (a sample that arrived
    fastest defines the mapping; later ones were only delayed more). A header more than
    ``tolerance`` [s] older than the previous one (the robot restarted, its clock jumped)
    starts the mapping afresh."""

    def __init__(self, window: float = 2.0, tolerance: float = 0.25) -> None:
        self.window = window
        self.tolerance = tolerance
        # (arrival, offset) of the samples that can still be the window's minimum: offsets
        # increase from the front (the minimum) to the back, so a lookup is O(1) - it sits
        # on the sensor-to-command path, once per command.
        self._offsets: collections.deque = collections.deque()
        self._last_header = -math.inf

    def add(self, header: float, arrival: float) -> None:
        if header < self._last_header - self.tolerance:
            self._offsets.clear()
        self._last_header = header
        offset = arrival - header
        while self._offsets and self._offsets[-1][1] >= offset:
            self._offsets.pop()  # never the minimum again: this one is smaller and stays longer
        self._offsets.append((arrival, offset))
        while self._offsets[0][0] < arrival - self.window:
            self._offsets.popleft()

    def to_local(self, header: float, arrival: float) -> float:
        """The sample time on the monotonic clock of a message stamped ``header`` that
        arrived at ``arrival`` (never later than its arrival); ``arrival`` before any sample."""
        if not self._offsets:
            return arrival
        return min(header + self._offsets[0][1], arrival)


class PoseHistory:
    """Odometry samples ``(header [s], arrival [s], x, y, θ)`` of the last ``window`` seconds."""

    def __init__(self, window: float = 2.0, tolerance: float = 0.25) -> None:
        self.window = window
        self.tolerance = tolerance  # how far outside the history a header may lie [s]
        self._samples: collections.deque = collections.deque()
        self._clock = ClockMap(window, tolerance)

    def add(self, header: float, arrival: float, x: float, y: float, theta: float) -> None:
        if self._samples and header <= self._samples[-1][0]:
            # A robot restart or clock jump: the old history describes another timeline.
            if header < self._samples[-1][0] - self.tolerance:
                self._samples.clear()  # (the ClockMap restarts itself)
            else:
                return
        self._samples.append((header, arrival, x, y, theta))
        self._clock.add(header, arrival)
        while self._samples and self._samples[0][0] < header - self.window:
            self._samples.popleft()

    def latest(self) -> np.ndarray | None:
        if not self._samples:
            return None
        _, _, x, y, th = self._samples[-1]
        return np.array([x, y, th])

    def at(self, header: float, arrival: float) -> tuple[np.ndarray, float] | None:
        """``(pose (3,), monotonic sample time)`` of a frame stamped ``header`` that
        arrived at ``arrival``; the latest pose and ``arrival`` if the header is not
        on the odometry timeline; None without any odometry."""
        if not self._samples:
            return None
        first, last = self._samples[0][0], self._samples[-1][0]
        if not (math.isfinite(header) and first - self.tolerance <= header <= last + self.tolerance):
            return self.latest(), arrival
        stamp = self._clock.to_local(header, arrival)
        if header <= first:
            return np.array(self._samples[0][2:]), stamp
        if header >= last:
            return self.latest(), stamp
        hs = [s[0] for s in self._samples]
        i = int(np.searchsorted(hs, header))  # hs[i-1] < header <= hs[i]
        h0, _, x0, y0, t0 = self._samples[i - 1]
        h1, _, x1, y1, t1 = self._samples[i]
        u = (header - h0) / (h1 - h0)
        theta = _wrap(t0 + u * _wrap(t1 - t0))
        return np.array([x0 + u * (x1 - x0), y0 + u * (y1 - y0), theta]), stamp
