"""Crash safety: a server process killed with SIGKILL mid-trial loses nothing it confirmed;
on restart the running trial is ``interrupted`` (kept) and re-queued."""

from __future__ import annotations

import os
import queue
import re
import signal
import sqlite3
import subprocess
import sys
import threading
from pathlib import Path

import httpx
import numpy as np

from tests.app.apptest_support import PERSON, wait_for

ROOT = Path(__file__).resolve().parents[2]
PASSWORD = "restart-test-password"
LINK = "sim"  # the embedded simulator, as `pedsafe serve` runs by default


class ServerProcess:
    def __init__(self, data: Path, time_scale: float = 2.0) -> None:
        env = dict(os.environ, PEDSAFE_PASSWORD=PASSWORD,
                   PYTHONPATH=str(ROOT))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--data", str(data), "--port", "0",
             "--time-scale", str(time_scale), "--link", LINK],
            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: queue.Queue = queue.Queue()
        self.output: list[str] = []
        threading.Thread(target=self._pump, daemon=True).start()
        self.base = None
        while self.base is None:
            try:
                line = self.lines.get(timeout=60)
            except queue.Empty:
                self.kill()
                raise AssertionError("server did not start:\n" + "".join(self.output)) from None
            if line is None:
                raise AssertionError("server exited:\n" + "".join(self.output))
            m = re.search(r"console: (http://[\d.]+:\d+)/console.html", line)
            if m:
                self.base = m.group(1)
        self.http = httpx.Client(base_url=self.base, timeout=30)

    def _pump(self) -> None:
        for line in self.proc.stdout:
            self.output.append(line)
            self.lines.put(line)
        self.lines.put(None)

    def login(self) -> dict:
        tok = self.http.post("/api/login", json={"password": PASSWORD}).json()["token"]
        return {"Authorization": f"Bearer {tok}"}

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=30)
        self.http.close() if hasattr(self, "http") else None


def test_sigkill_mid_trial_loses_nothing_confirmed(tmp_path):
    data = tmp_path / "data"
    srv = ServerProcess(data)
    try:
        h = srv.login()
        http = srv.http
        assert http.put("/api/study", json={"blinded": False}, headers=h).status_code == 200
        p1 = http.post("/api/participants", json=PERSON, headers=h).json()
        p2 = http.post("/api/participants", json={**PERSON, "code": "P02", "age": 41}, headers=h).json()
        t1, t2, t3 = (x["trial_id"] for x in p1["schedule"][:3])
        assert http.post(f"/api/trials/{t1}/arm", headers=h).status_code == 200
        assert http.post(f"/api/trials/{t1}/start", headers=h).status_code == 200
        done = wait_for(lambda: (t := http.get(f"/api/trials/{t1}", headers=h).json())["state"] == "finished"
                        and t, timeout=120, what="first trial to finish")
        r = http.post(f"/api/trials/{t1}/survey", json=dict(comfort=5, smoothness=4, distance=3, speed=2),
                      headers={"Authorization": f"Bearer {p1['survey_token']}"})
        assert r.status_code == 201
        assert http.post(f"/api/trials/{t2}/arm", headers=h).status_code == 200
        assert http.post(f"/api/trials/{t2}/start", headers=h).status_code == 200
        wait_for(lambda: http.get(f"/api/trials/{t2}", headers=h).json()["state"] == "running",
                 timeout=60, what="second trial running")
        wait_for(lambda: http.get("/api/status", headers=h).json()["trial"]["elapsed"] > 1.0,
                 timeout=60, what="trial under way")
    finally:
        srv.kill()
    assert srv.proc.returncode == -signal.SIGKILL

    # The database file is consistent and holds every confirmed write, read independently.
    con = sqlite3.connect(data / "pedsafe.db")
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    assert con.execute("select state from trial where id=?", (t2,)).fetchone()[0] == "running"
    con.close()

    srv = ServerProcess(data)
    try:
        assert any("interrupted by the last shutdown" in line and str(t2) in line for line in srv.output)
        http = srv.http
        # The old token survives the restart (stored hashed in the database).
        assert http.get("/api/study", headers=h).status_code == 200
        assert http.get("/api/study", headers=h).json()["blinded"] is False
        people = http.get("/api/participants", headers=h).json()
        assert [(p["code"], p["age"]) for p in people] == [("P01", 30), ("P02", 41)]
        assert people[1]["survey_token"] == p2["survey_token"]
        first = http.get(f"/api/trials/{t1}", headers=h).json()
        assert first["state"] == "rated" and first["ratings"] == dict(comfort=5, smoothness=4, distance=3, speed=2)
        assert first["metrics"] == done["metrics"] and first["has_series"]
        series = np.load(data / "trials" / f"{(data / 'study-id').read_text().strip()}-{t1}.npz")
        assert series["t"].size > 10 and np.all(np.diff(series["t"]) > 0)
        second = http.get(f"/api/trials/{t2}", headers=h).json()
        assert second["state"] == "interrupted" and "server stopped" in second["reason"]
        repl = http.get(f"/api/trials/{second['replaced_by']}", headers=h).json()
        assert repl["state"] == "scheduled" and repl["variant"] == second["variant"] and repl["index"] == 21
        assert repl["n"] == 20
        # The study carries on: the next trial in the schedule can run.
        assert http.post(f"/api/trials/{t3}/arm", headers=h).status_code == 200
        assert http.get("/api/health").json()["ok"] is True
    finally:
        srv.kill()


def test_sigterm_shutdown_marks_running_trial_interrupted(tmp_path):
    data = tmp_path / "data"
    srv = ServerProcess(data)
    try:
        h = srv.login()
        p = srv.http.post("/api/participants", json=PERSON, headers=h).json()
        tid = p["schedule"][0]["trial_id"]
        srv.http.post(f"/api/trials/{tid}/arm", headers=h)
        srv.http.post(f"/api/trials/{tid}/start", headers=h)
        wait_for(lambda: srv.http.get(f"/api/trials/{tid}", headers=h).json()["state"] == "running",
                 timeout=60, what="running")
        srv.proc.send_signal(signal.SIGTERM)
        assert srv.proc.wait(timeout=60) in (0, -signal.SIGTERM)  # uvicorn re-raises the signal after a clean shutdown
    finally:
        srv.kill()
    con = sqlite3.connect(data / "pedsafe.db")
    state, reason, path = con.execute("select state, reason, series_path from trial where id=?", (tid,)).fetchone()
    assert state == "interrupted" and "shut down" in reason and path  # the partial series is kept
    n = con.execute("select count(*) from trial where requeued_from=?", (tid,)).fetchone()[0]
    assert n == 1
