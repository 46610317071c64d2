"""Whether the robot at the other end of a zenoh session is ``pedsafe emulate``.

The emulator (robot_link.emulator.node) declares a liveliness token on ``ALIVE_KEY`` for
as long as its session lives; a real robot (zenoh-bridge-ros2dds, rmw_zenoh nodes)
declares none. ZenohLink watches it so that trials run against the emulator are stored
as simulated, and re-reads it at every arm: the emulator may start after the console, or
give way to the real robot, while the console runs.

The key is not under the ROS namespace: like the emulator's control keys
(``pedsafe/emulator/...``) it lies outside the ROS key space of the bridge.
"""

from __future__ import annotations

import threading

import zenoh

# robot_link.emulator.core.CONTROL_PREFIX + "/alive"; here, so the link need not import the emulator.
ALIVE_KEY = "pedsafe/emulator/alive"


class EmulatorPresence:
    """A liveliness subscriber on ``ALIVE_KEY``; ``alive`` while an emulator's token is.

    zenoh reports the key, not each token: with two emulators on one key (a broken setup:
    both would publish odometry) the first to go reports it gone."""

    def __init__(self, session: zenoh.Session) -> None:
        self._lock = threading.Lock()
        self._alive = False
        # history: a token declared before this subscriber (the emulator started first) is
        # reported too, within milliseconds of the declaration.
        self._sub = session.liveliness().declare_subscriber(ALIVE_KEY, self._on_sample, history=True)

    def _on_sample(self, sample) -> None:
        with self._lock:  # a zenoh thread: flag only
            self._alive = sample.kind == zenoh.SampleKind.PUT

    @property
    def alive(self) -> bool:
        with self._lock:
            return self._alive
