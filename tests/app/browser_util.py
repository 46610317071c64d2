"""Live server + real chromium for the browser tests (imported explicitly; no conftest).

``live_server`` runs the real app (``app.web.server.create_app``) under uvicorn in a
thread (``Server.run``; ready once ``started``) on a free loopback port, with a
temporary data dir. ``browser`` launches Debian's /usr/bin/chromium through
playwright's sync API (no downloaded browser).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import uvicorn

from app.web.server import ServerConfig, create_app
from tests.app.apptest_support import free_port

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"


def wait_until(pred, timeout: float = 60.0, what: str = "condition", interval: float = 0.05):
    """Poll ``pred`` until it returns something truthy (a bound on waiting, not a speed check)."""
    deadline = time.monotonic() + timeout
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(interval)


class LiveServer:
    def __init__(self, app: Any, server: uvicorn.Server, thread: threading.Thread, port: int):
        self.app = app
        self.server = server
        self.thread = thread
        self.port = port
        self.url = f"http://127.0.0.1:{port}"

    @property
    def lab(self):
        return self.app.state.lab


@contextmanager
def live_server(data_dir: Path, *, password: str, time_scale: float = 5.0,
                **config: Any) -> Iterator[LiveServer]:
    port = free_port()
    cfg = ServerConfig(data_dir=Path(data_dir), host="127.0.0.1", port=port, password=password,
                       time_scale=time_scale, **config)
    app = create_app(cfg)
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning",
                                           lifespan="on"))
    thread = threading.Thread(target=server.run, name="pedsafe-test-uvicorn", daemon=True)
    thread.start()
    try:
        wait_until(lambda: server.started or not thread.is_alive(), 60, "uvicorn to start")
        if not server.started:
            raise RuntimeError("uvicorn exited before starting (see the log above)")
        yield LiveServer(app, server, thread, port)
    finally:
        server.should_exit = True
        thread.join(timeout=30)


@contextmanager
def browser() -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    if not Path(CHROMIUM).exists():  # fail with what to install, as pg_util does (a skip would hide it)
        raise RuntimeError(f"no browser at {CHROMIUM}: apt-get install chromium (.ci/run installs it)")
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        try:
            yield b
        finally:
            b.close()


def shot(page: Any, name: str, full_page: bool = True) -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    path = ARTIFACTS / f"{name}.png"
    page.screenshot(path=str(path), full_page=full_page)
    return path


class Api:
    """An independent look at a live server's state: plain HTTP as the experimenter, not
    through the page under test."""

    def __init__(self, url: str, password: str):
        self.c = httpx.Client(base_url=url, timeout=30)
        tok = self.c.post("/api/login", json={"password": password}).json()["token"]
        self.h = {"Authorization": f"Bearer {tok}"}

    def get(self, path):
        r = self.c.get(path, headers=self.h)
        assert r.status_code == 200, r.text
        return r.json()

    def post(self, path, body=None):
        return self.c.post(path, json=body, headers=self.h)

    def trial(self, tid):
        return self.get(f"/api/trials/{tid}")
