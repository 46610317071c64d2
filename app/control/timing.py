"""Tick timing of the control loop: period, jitter and compute time over a rolling window,
and the liveness watch that stops the robot when ticks stop completing.

``period`` is the wall time between the starts of consecutive ticks, ``jitter``
its deviation from the nominal period ``1 / (rate_hz * time_scale)``, ``compute``
the time a tick spent working (observe, navigate, command, sinks). Percentiles
are computed on request (the console, telemetry), never on the control thread.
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

    def __init__(self, nominal_period: float, window: int = 500) -> None:
        self.nominal = nominal_period
        self._period = np.full(window, np.nan)
        self._compute = np.full(window, np.nan)
        self._i = 0
        self.ticks = 0
        self.overruns = 0

    def add(self, period: float, compute: float) -> None:
        j = self._i % self._period.size
        self._period[j] = period
        self._compute[j] = compute
        self._i += 1
        self.ticks += 1
        if compute > self.nominal:
            self.overruns += 1

    def snapshot(self) -> dict[str, Any]:
        """Percentiles in milliseconds (None before the first tick)."""
        p = self._period.copy()
        c = self._compute.copy()
        p, c = p[np.isfinite(p)], c[np.isfinite(c)]

        def pct(a: np.ndarray, q: float) -> float | None:
            return round(float(np.percentile(a, q)) * 1e3, 3) if a.size else None

        return {
            "period_p50_ms": pct(p, 50), "period_p99_ms": pct(p, 99),
            "compute_p50_ms": pct(c, 50), "compute_p99_ms": pct(c, 99),
            "jitter_p99_ms": pct(np.abs(p - self.nominal), 99),
            "nominal_period_ms": round(self.nominal * 1e3, 3),
            "ticks": self.ticks, "overruns": self.overruns,
        }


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
