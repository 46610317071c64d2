"""The robot link's state as JSON-safe dicts for the console: health, counters, latency.

Apart from app/lab/service.py because these only translate a link's own reports (any link:
only a ``Diagnostics`` one, ZenohLink, has ``stats()``/``latency()``) and never touch the
study.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from app.common.finite import finite_or_none, json_safe
from robot_link.base import Diagnostics, Health, RealtimeThreads, RobotLink

log = logging.getLogger("pedsafe.lab")


def _report(what: str, fn: Callable[[], Any]) -> dict[str, Any] | None:
    """``fn()`` JSON-safe; None if it raised (logged: diagnostics must not break the status
    page or telemetry)."""
    try:
        return json_safe(fn())
    except Exception:
        log.exception("link %s failed", what)
        return None


def link_latency(link: RobotLink) -> dict[str, Any] | None:
    """The link's sensor-to-command latency percentiles [ms] (ZenohLink.latency()); None for a
    link without them (the simulator: its observations are made at the tick)."""
    return _report("latency", link.latency) if isinstance(link, Diagnostics) else None


def link_stats(link: RobotLink) -> dict[str, Any] | None:
    """The link's own counters (ZenohLink.stats(): received/rejected per input, latency), JSON-safe;
    None for a link without them."""
    return _report("stats", link.stats) if isinstance(link, Diagnostics) else None


def link_realtime(link: RobotLink) -> dict[str, Any] | None:
    """The link's real-time report (robot.toml ``[realtime]`` or ``serve --realtime``:
    ``priority``, the ``threads`` at it, why any was ``refused``); None for a link without a
    real-time path."""
    return _report("realtime", link.realtime.as_dict) if isinstance(link, RealtimeThreads) else None


def health_dict(h: Health) -> dict[str, Any]:
    return {"ok": bool(h.ok), "link_up": bool(h.link_up), "estop": bool(h.estop),
            "odom_age": finite_or_none(h.odom_age), "perception_age": finite_or_none(h.perception_age),
            "reasons": list(h.reasons), "battery_voltage": finite_or_none(h.battery_voltage)}
