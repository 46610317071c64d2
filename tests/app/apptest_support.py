"""Shared helpers of the app tests (imported explicitly; no conftest so the folder stays shared)."""

from __future__ import annotations

import time
import warnings
from contextlib import contextmanager

warnings.filterwarnings("ignore", message=".*httpx.*")

from fastapi.testclient import TestClient  # noqa: E402

from app.server import ServerConfig, create_app  # noqa: E402
from app_fake_robot import FakeLink  # noqa: E402

PASSWORD = "correct-horse-battery"
PERSON = dict(code="P01", age=30, gender="female", experience="none", trust=4, consent=True)


def wait_for(pred, timeout=60.0, what="condition"):
    """Poll ``pred`` until truthy (a bound on waiting, not a speed assertion)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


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
def serve(tmp_path, time_scale=25.0, link=None, **kw):
    link = link or FakeLink()
    cfg = ServerConfig(data_dir=tmp_path / "data", password=PASSWORD, time_scale=time_scale,
                       link_factory=lambda c, s: link, **kw)
    with TestClient(create_app(cfg)) as client:
        yield Server(client, link, tmp_path / "data")
