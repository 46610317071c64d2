"""Tick timing of the control loop: period, jitter and compute time over a rolling window,
and the liveness watch that stops the robot when ticks stop completing.

``period`` is the wall time between the starts of consecutive ticks, ``jitter``
its deviation from the nominal period ``1 / (rate_hz * time_scale)``, ``compute``
the time a tick spent working (observe, navigate, command, sinks). Percentiles
are computed on request (the console, telemetry), never on the control thread, and at
most once per ``max_age`` (0.1 s): five telemetry sockets at 20 Hz asked 100 times a
second, which took a third of the web server's event loop (py-spy, under
bench/bench_loop_load.py) and, through the GIL, the loop's own jitter with it.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

log = logging.getLogger("pedsafe.control")


class LoopStats:
    """Rolling tick timing over the last ``window`` ticks (period, jitter, compute) [s]."""

    def __init__(self, nominal_period: float, window: int = 500, max_age: float = 0.1,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.nominal = nominal_period
        self._period = np.full(window, np.nan)
        self._compute = np.full(window, np.nan)
        self._i = 0
        self.ticks = 0
        self.overruns = 0
        self.max_age = max_age  # [s] percentiles this recent are reused (the window: 10 s at 50 Hz)
        self._clock = clock
        self._cached: tuple[float, int, dict[str, Any]] | None = None  # (when, ticks, percentiles)

    def add(self, period: float, compute: float) -> None:
        j = self._i % self._period.size
        self._period[j] = period
        self._compute[j] = compute
        self._i += 1
        self.ticks += 1
        if compute > self.nominal:
            self.overruns += 1

    def snapshot(self) -> dict[str, Any]:
        """Percentiles in milliseconds (None before the first tick), reused while no tick
        came or for ``max_age``; ``ticks`` and ``overruns`` always current."""
        now, ticks, cached = self._clock(), self.ticks, self._cached
        if cached is None or (cached[1] != ticks and now - cached[0] >= self.max_age):
            cached = self._cached = (now, ticks, self._percentiles())
        return {**cached[2], "nominal_period_ms": round(self.nominal * 1e3, 3),
                "ticks": ticks, "overruns": self.overruns}

    def _percentiles(self) -> dict[str, float | None]:
        # One row per tick (the window has period and compute of the same ticks): a single
        # percentile call for all five figures.
        ok = np.isfinite(self._period) & np.isfinite(self._compute)
        p, c = self._period[ok], self._compute[ok]
        names = ("period_p50_ms", "period_p99_ms", "compute_p50_ms", "compute_p99_ms", "jitter_p99_ms")
        if not p.size:
            return dict.fromkeys(names, None)
        q = np.percentile(np.stack([p, c, np.abs(p - self.nominal)]), [50, 99], axis=1)  # (q, row)
        values = (q[0, 0], q[1, 0], q[0, 1], q[1, 1], q[1, 2])
        return {n: round(float(v) * 1e3, 3) for n, v in zip(names, values, strict=True)}


class StallWatch:
    """Calls ``on_stall()`` from its own thread once no tick has completed for ``timeout`` [s].

    Wall time (``time.monotonic``): it guards a loop that is dead or hung (a blocked
    sink, navigator or link call), which no simulated clock would notice. It wakes
    every ``timeout / 4`` and counts only the time it watched: a wake-up that comes
    late (the whole process was held up, the watch with it, as on a loaded machine)
    counts as at most two periods, so a pause of everything, during which nothing
    here could act anyway, does not pass for a hung loop; a hung loop is acted on
    within ``1.25 * timeout`` while the process runs. ``on_stall`` returns True when
    it acted (then it is not called again until a tick completes) and False when
    there was nothing to guard (asked again later).
    """

    def __init__(self, timeout: float, on_stall: Callable[[], bool],
                 on_start: Callable[[], object] | None = None) -> None:
        if not timeout > 0:
            raise ValueError(f"stall_timeout_s: must be > 0, got {timeout!r}")
        self.timeout = float(timeout)
        self.on_stall = on_stall
        self.on_start = on_start  # called first thing on the watch's thread (real-time priority)
        self._done = time.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def tick_done(self) -> None:
        self._done = time.monotonic()

    def stalled_for(self) -> float:
        """Wall seconds since the last completed tick."""
        return time.monotonic() - self._done

    def start(self) -> None:
        if self._thread is not None:
            return
        self._done = time.monotonic()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="pedsafe-control-watch", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def _run(self) -> None:
        if self.on_start is not None:
            self.on_start()
        period = self.timeout / 4
        prev = last_done = self._done
        watched, acted = 0.0, False  # silence watched since the last completed tick [s]
        while not self._stop.wait(period):
            now, done = time.monotonic(), self._done
            if done != last_done:
                last_done, acted = done, False
                watched = min(now - done, 2 * period)
            else:
                watched += min(now - prev, 2 * period)
            prev = now
            if watched <= self.timeout or acted:
                continue
            try:
                acted = bool(self.on_stall())
            except Exception:  # the watch must outlive whatever failed
                log.exception("stall handler failed")
