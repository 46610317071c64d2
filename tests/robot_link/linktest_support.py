"""Helpers the robot_link tests share: a free loopback port, a listening peer session, a
bounded wait and a stand-in control loop that keeps commanding a link."""

from __future__ import annotations

import json
import socket
import threading
import time
from contextlib import contextmanager

import zenoh


def listening_peer(port: int) -> zenoh.Session:
    """A zenoh peer session listening on loopback ``port``, connecting nowhere, no scouting:
    the robot's side of a rig, which the link under test connects to."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("connect/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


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


@contextmanager
def commanding(link, v: float, omega: float = 0.0, rate: float = 50.0):
    """Inside the block a thread asks ``link`` for (v, omega) at ``rate`` Hz, as a control loop
    would: a zero seen on cmd_vel meanwhile is the link's doing (a watchdog, an E-STOP), never
    the command timing out for want of a fresh one."""
    stop = threading.Event()

    def run() -> None:
        while not stop.is_set():
            link.command(v, omega)
            stop.wait(1.0 / rate)

    thread = threading.Thread(target=run, name="test-commanding", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()
