"""What the E-STOP timing tests share (imported explicitly; no conftest): the robot's side of
the link with the time each command reached it, a teleop flood, and the E-STOP timed from
the robot's side.

* :class:`TimedSimLink`: the real SimLink; ``cmds`` every command it received as
  (monotonic [s], v, omega), a zero from ``stop()`` included.
* :class:`ZenohRobot`: a listening zenoh peer standing in for the robot (odometry at
  50 Hz, both cameras and the lidar at 10 Hz, so the link is healthy and passes commands);
  ``cmds`` every cmd_vel it received, with its arrival time.
* :class:`TeleopFlood`: a websocket client sending ``{"deadman": true, "v": ...}`` as fast as
  it can (or at ``hz``) on its own thread and event loop, each message stamped with its
  send time; ``last_sent`` the monotonic time of the last one sent.
* :func:`timed_estop`: ``POST /api/estop`` from a fresh connection; the HTTP answer time
  and the time of the zero that stopped the robot for good, both from the request's send.
"""

from __future__ import annotations

import asyncio
import json
import threading
import time

import httpx
import numpy as np
import zenoh

from robot_link.config import key_expr, load_config
from robot_link.ros import msgs, msgs_sensors
from robot_link.sim_link import SimLink


class TimedSimLink(SimLink):
    def __init__(self, *a, **kw):
        self.cmds: list[tuple[float, float, float]] = []
        self._cmds_lock = threading.Lock()
        super().__init__(*a, **kw)

    def command(self, v, omega):
        super().command(v, omega)
        with self._cmds_lock:
            self.cmds.append((time.monotonic(), float(v), float(omega)))

    def stop(self):
        super().stop()
        with self._cmds_lock:
            self.cmds.append((time.monotonic(), 0.0, 0.0))

    def commands(self):
        with self._cmds_lock:
            return list(self.cmds)


class ZenohRobot:
    """The robot's side of a zenoh link on loopback ``port`` (a listening peer)."""

    def __init__(self, port: int) -> None:
        self.cfg = load_config()
        ros, t = self.cfg.ros, self.cfg.topics
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        conf.insert_json5("connect/endpoints", "[]")
        conf.insert_json5("scouting/multicast/enabled", "false")
        self.session = zenoh.open(conf)
        self.cmds: list[tuple[float, float, float]] = []
        self._lock = threading.Lock()
        self.session.declare_subscriber(key_expr(t.cmd_vel, msgs.TWIST, ros), self._on_cmd)
        self._odom = self.session.declare_publisher(key_expr(t.odom, msgs.ODOMETRY, ros))
        self._cams = [(self.session.declare_publisher(key_expr(self.cfg.camera_topic(c), msgs.OBJECTS_STAMPED,
                                                               ros)), c.name) for c in self.cfg.cameras]
        self._lidar = self.session.declare_publisher(key_expr(t.lidar, msgs.POINTCLOUD2, ros))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._feed, name="test-zenoh-robot", daemon=True)
        self._thread.start()

    def _on_cmd(self, sample) -> None:
        t = time.monotonic()
        v, w = msgs.decode_twist(sample.payload.to_bytes())
        with self._lock:
            self.cmds.append((t, float(v), float(w)))

    def commands(self):
        with self._lock:
            return list(self.cmds)

    def _feed(self) -> None:
        k, next_t = 0, time.monotonic()
        while not self._stop.is_set():
            now = time.time()
            self._odom.put(msgs.encode_odometry(msgs.OdomSample(now, 0.0, 0.0, 0.0, 0.0, 0.0)))
            if k % 5 == 0:
                for pub, name in self._cams:
                    pub.put(msgs_sensors.encode_objects(msgs_sensors.make_camera_objects(now, name,
                                                                                         np.zeros((0, 3)))))
                self._lidar.put(msgs_sensors.encode_pointcloud(now, "livox_frame", np.ones((10, 3))))
            k += 1
            next_t += 0.02
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.session.close()


class TeleopFlood:
    """``with TeleopFlood(port, token, v):`` floods /ws/teleop until the block ends."""

    def __init__(self, port: int, token: str, v: float = 0.5, hz: float | None = None) -> None:
        self.url = f"ws://127.0.0.1:{port}/ws/teleop?token={token}"
        self.v = v
        self.hz = hz
        self.sent = 0
        self.last_sent = float("nan")
        self.replies: list[dict] = []
        self._go = threading.Event()
        self._sending = True
        self._done = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=lambda: asyncio.run(self._main()), name="test-teleop-flood",
                                        daemon=True)

    def __enter__(self) -> TeleopFlood:
        self._thread.start()
        assert self._go.wait(30), f"teleop flood did not connect ({self._error!r})"
        return self

    def stop_sending(self) -> None:
        """Stop sending, the socket left open (so only the deadman can stop the robot)."""
        self._sending = False

    def __exit__(self, *exc) -> None:
        self._sending = False
        self._done.set()
        self._thread.join(30)

    async def _main(self) -> None:
        from websockets.asyncio.client import connect

        try:
            async with connect(self.url, max_queue=None) as ws:
                async def read() -> None:
                    async for text in ws:
                        if len(self.replies) < 100_000:
                            self.replies.append(json.loads(text))
                reader = asyncio.create_task(read())
                self._go.set()
                while not self._done.is_set():
                    if not self._sending:
                        await asyncio.sleep(0.01)
                        continue
                    self.last_sent = time.monotonic()
                    await ws.send(json.dumps({"deadman": True, "v": self.v, "omega": 0.0,
                                              "t": self.last_sent * 1e3}))
                    self.sent += 1
                    await asyncio.sleep(1.0 / self.hz if self.hz else 0)
                reader.cancel()
        except BaseException as exc:  # reported by __enter__ or the test
            self._error = exc
            self._go.set()


def zero_run_start(cmds, after: float) -> float | None:
    """When the commands ``(t, v, omega)`` after ``after`` went to zero for good: the first of
    the trailing run of zeros (None if the last one is not zero)."""
    later = [c for c in cmds if c[0] > after]
    if not later or later[-1][1:3] != (0.0, 0.0):
        return None
    moving = [i for i, c in enumerate(later) if c[1:3] != (0.0, 0.0)]
    return later[moving[-1] + 1 if moving else 0][0]


def timed_estop(base_url: str, commands, settle: float = 0.3, path: str = "/api/estop") -> tuple[float, float, dict]:
    """(HTTP answer [s], zero on the robot [s], answer body), both from the request's send;
    ``commands()`` the robot side's (t, v, omega) list. Waits ``settle`` after the answer so
    a non-zero that came after the zero would show."""
    with httpx.Client(base_url=base_url, timeout=30) as c:
        t0 = time.monotonic()
        r = c.post(path)
        t_answer = time.monotonic() - t0
    assert r.status_code == 200, r.text
    time.sleep(settle)
    zero_at = zero_run_start(commands(), t0)
    assert zero_at is not None, f"the robot was not stopped for good: {commands()[-5:]}"
    return t_answer, zero_at - t0, r.json()


def running_trial(base_url: str, password: str, person: dict) -> int:
    """Register ``person``, arm and start their first trial; its id once it runs (the robot
    driving itself, so no teleop message is needed to keep it moving)."""
    with httpx.Client(base_url=base_url, timeout=30) as c:
        token = c.post("/api/login", json={"password": password}).json()["token"]
        c.headers["Authorization"] = f"Bearer {token}"
        r = c.post("/api/participants", json=person)
        assert r.status_code == 201, r.text
        tid = r.json()["schedule"][0]["trial_id"]
        assert c.post(f"/api/trials/{tid}/arm").status_code == 200
        assert c.post(f"/api/trials/{tid}/start").status_code == 200
        deadline = time.monotonic() + 60
        while c.get(f"/api/trials/{tid}").json()["state"] != "running":
            assert time.monotonic() < deadline, "the trial did not start running"
            time.sleep(0.05)
    return tid
