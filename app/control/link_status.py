"""The robot link's state as JSON-safe dicts for the console: health, counters, latency.

Apart from app/lab/service.py because these only translate a link's own reports (any link:
the optional ``stats()``/``latency()`` of ZenohLink are looked up, not required) and
never touch the study.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

log = logging.getLogger("pedsafe.lab")


def json_safe(x):
    """Nested dicts/lists of numbers as JSON can carry them: non-finite -> None, keys str."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, (bool, int, str)) or x is None:
        return x
    x = float(x)
    return x if np.isfinite(x) else None


def _report(link, method: str) -> dict[str, Any] | None:
    """``link.<method>()`` JSON-safe; None for a link without it, or if it raised (logged:
    diagnostics must not break the status page or telemetry)."""
    fn = getattr(link, method, None)
    if not callable(fn):
        return None
    try:
        return json_safe(fn())
    except Exception:
        log.exception("link %s failed", method)
        return None


def link_latency(link) -> dict[str, Any] | None:
    """The link's sensor-to-command latency percentiles [ms] (ZenohLink.latency()); None for a
    link without them (the simulator: its observations are made at the tick)."""
    return _report(link, "latency")


def link_stats(link) -> dict[str, Any] | None:
    """The link's own counters (ZenohLink.stats(): received/rejected per input, latency), JSON-safe;
    None for a link without them."""
    return _report(link, "stats")


def link_realtime(link) -> dict[str, Any] | None:
    """The link's real-time report (robot.toml ``[realtime]``: ``priority``, the ``threads``
    at it, why any was ``refused``); None for a link without a real-time path (the simulator)."""
    return _report(getattr(link, "realtime", None), "as_dict")


def health_dict(h) -> dict[str, Any]:
    def fin(x):
        return float(x) if x is not None and np.isfinite(x) else None

    return {"ok": bool(h.ok), "link_up": bool(h.link_up), "estop": bool(h.estop),
            "odom_age": fin(h.odom_age), "perception_age": fin(h.perception_age),
            "reasons": list(h.reasons), "battery_voltage": fin(h.battery_voltage)}
