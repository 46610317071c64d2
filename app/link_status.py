"""The robot link's state as JSON-safe dicts for the console: health, counters, latency.

Apart from app/service.py because these only translate a link's own reports (any link:
the optional ``stats()``/``latency()`` of ZenohLink are looked up, not required) and
never touch the study.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

log = logging.getLogger("pedsafe.lab")


def link_latency(link) -> dict[str, Any] | None:
    """The link's sensor-to-command latency percentiles [ms] (ZenohLink.latency()); None for a
    link without them (the simulator: its observations are made at the tick)."""
    latency = getattr(link, "latency", None)
    if not callable(latency):
        return None
    try:
        return {k: (float(v) if np.isfinite(v) else None) for k, v in latency().items()}
    except Exception:  # diagnostics must not break telemetry
        log.exception("link latency failed")
        return None


def link_stats(link) -> dict[str, Any] | None:
    """The link's own counters (ZenohLink.stats(): received/rejected per input, latency), JSON-safe;
    None for a link without them."""
    def safe(x):
        if isinstance(x, dict):
            return {str(k): safe(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [safe(v) for v in x]
        if isinstance(x, (bool, int, str)) or x is None:
            return x
        x = float(x)
        return x if np.isfinite(x) else None

    stats = getattr(link, "stats", None)
    if not callable(stats):
        return None
    try:
        return safe(stats())
    except Exception:  # diagnostics must not break the status page
        log.exception("link stats failed")
        return None


def health_dict(h) -> dict[str, Any]:
    def fin(x):
        return float(x) if x is not None and np.isfinite(x) else None

    return {"ok": bool(h.ok), "link_up": bool(h.link_up), "estop": bool(h.estop),
            "odom_age": fin(h.odom_age), "perception_age": fin(h.perception_age),
            "reasons": list(h.reasons), "battery_voltage": fin(h.battery_voltage)}
