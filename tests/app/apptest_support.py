"""Shared helpers of the app tests (imported explicitly; no conftest so the folder stays shared)."""

from __future__ import annotations

import socket
import time
import warnings
from contextlib import contextmanager

warnings.filterwarnings("ignore", message=".*httpx.*")

from fastapi.testclient import TestClient  # noqa: E402

from app.web.server import ServerConfig, create_app  # noqa: E402
from robot_link.base import Health  # noqa: E402
from robot_link.sim_link import SimLink  # noqa: E402

PASSWORD = "correct-horse-battery"
PERSON = dict(code="P01", age=30, gender="female", experience="none", trust=4, consent=True)


def free_port() -> int:
    """A TCP port free on the loopback now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def zenoh_link_from_toml(data_dir, sections: str, **config):
    """The server's zenoh link (``make_link``) from a lab's robot.toml: a peer listening on a
    free loopback port, plus ``sections`` (more TOML); yields ``(link, port)``, closed after."""
    from app.web.server import make_link

    port = free_port()
    toml = data_dir / "robot.toml"
    toml.write_text(f'[zenoh]\nmode = "peer"\nconnect = []\nlisten = ["tcp/127.0.0.1:{port}"]\n{sections}')
    link = make_link(ServerConfig(data_dir=data_dir, link="zenoh", robot_config=toml, **config), "facing")
    try:
        yield link, port
    finally:
        link.close()


def wait_for(pred, timeout=60.0, what="condition"):
    """Poll ``pred`` until truthy (a bound on waiting, not a speed assertion)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


class ProbedSimLink(SimLink):
    """The real SimLink, plus what a test needs to see and break: the commands it got,
    the resets, and a switch that makes perception stale (as a failing camera would)."""

    def __init__(self, *a, **kw):
        self.commands: list[tuple[float, float]] = []
        self.resets: list[tuple] = []
        self.stale_perception = False
        super().__init__(*a, **kw)

    def reset(self, scenario=None, seed=None, traits=None):
        self.resets.append((scenario, seed, traits))
        super().reset(scenario, seed, traits)

    def command(self, v, omega):
        self.commands.append((v, omega))
        super().command(v, omega)

    def stop(self):
        self.commands.append((0.0, 0.0))
        super().stop()

    def health(self):
        h = super().health()
        if not self.stale_perception:
            return h
        return Health(ok=False, link_up=h.link_up, estop=h.estop, odom_age=h.odom_age, perception_age=5.0,
                      reasons=h.reasons + ("perception stale (5.0 s)",))

    @property
    def robot(self):
        return self.world.robot


class Server:
    def __init__(self, client: TestClient, link, data_dir):
        self.c = client
        self.link = link
        self.data_dir = data_dir
        tok = client.post("/api/login", json={"password": PASSWORD}).json()["token"]
        self.token = tok
        self.h = {"Authorization": f"Bearer {tok}"}

    @property
    def lab(self):
        return self.c.app.state.lab

    def get(self, path, **kw):
        return self.c.get(path, headers=kw.pop("headers", self.h), **kw)

    def post(self, path, json=None, **kw):
        return self.c.post(path, json=json, headers=kw.pop("headers", self.h), **kw)

    def put(self, path, json=None, **kw):
        return self.c.put(path, json=json, headers=kw.pop("headers", self.h), **kw)

    def register(self, code="P01", **kw):
        r = self.post("/api/participants", {**PERSON, "code": code, **kw})
        assert r.status_code == 201, r.text
        return r.json()

    def trial(self, tid):
        return self.get(f"/api/trials/{tid}").json()

    def run(self, tid, until=("finished",)):
        """Arm, start and wait for the trial to end; returns the trial."""
        r = self.post(f"/api/trials/{tid}/arm")
        assert r.status_code == 200, r.text
        r = self.post(f"/api/trials/{tid}/start")
        assert r.status_code == 200, r.text
        return wait_for(lambda: (t := self.trial(tid))["state"] in until and t, what=f"trial {tid} {until}")

    def rate(self, tid, token, **items):
        body = dict(comfort=4, smoothness=3, distance=5, speed=4) | items
        return self.c.post(f"/api/trials/{tid}/survey", json=body, headers={"Authorization": f"Bearer {token}"})


@contextmanager
def serve(tmp_path, time_scale=20.0, link=None, **kw):
    link = link or ProbedSimLink("facing", seed=0, time_scale=time_scale)
    # TestClient's requests name the host "testserver" (app/web/guards.py refuses unknown names).
    kw.setdefault("allowed_hosts", ("testserver",))
    cfg = ServerConfig(data_dir=tmp_path / "data", password=PASSWORD, time_scale=time_scale,
                       link_factory=lambda c, s: link, **kw)
    with TestClient(create_app(cfg)) as client:
        yield Server(client, link, tmp_path / "data")
