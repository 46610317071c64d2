"""Helpers the robot_link tests share: a free loopback port and a bounded wait."""

from __future__ import annotations

import socket
import time


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(pred, timeout: float = 3.0, step: float = 0.005):
    """Poll ``pred`` until it returns something truthy, for at most ``timeout`` [s] (a bound
    on waiting, not a speed assertion); its last value, so ``assert wait_for(...), why``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(step)
    return pred()
