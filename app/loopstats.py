"""Tick timing of the control loop: period, jitter and compute time over a rolling window.

``period`` is the wall time between the starts of consecutive ticks, ``jitter``
its deviation from the nominal period ``1 / (rate_hz * time_scale)``, ``compute``
the time a tick spent working (observe, navigate, command, sinks). Percentiles
are computed on request (the console, telemetry), never on the control thread.
"""

from __future__ import annotations

from typing import Any

import numpy as np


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
