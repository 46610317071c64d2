"""Schemathesis against a live ``pedsafe serve``: no 5xx, and every answer is in the OpenAPI.

The server runs as a user starts it (its own process, a real SQLite file, the embedded
simulator at 20x); schemathesis' command line reads its ``/openapi.json`` and sends what the
schema allows and what it does not (examples, coverage, fuzzing and stateful phases, bounded by
``--max-time``) with the experimenter's token and one registered participant. The checks are all
of schemathesis' but ``positive_data_acceptance``: the API refuses schema-valid bodies on rules
JSON Schema cannot state (``v_max`` <= ``v_limit``, parameters only for the study's variants,
settings frozen after the first trial, a participant code that is free), each with a 422 or 409
that is itself checked against the schema. ``/api/logout`` is left out: it would end the token
the rest of the run needs (logout is covered by test_api.py).
"""

from __future__ import annotations

import os
import queue
import re
import subprocess
import sys
import threading
from pathlib import Path

import httpx

from tests.app.apptest_support import PERSON

ROOT = Path(__file__).resolve().parents[2]
ST = Path(sys.executable).parent / "st"
PASSWORD = "schemathesis-password"
MAX_TIME_S = 45  # the whole schemathesis run; with start-up the test stays near a minute and a half


def start_server(data: Path) -> tuple[subprocess.Popen, str]:
    env = dict(os.environ, PEDSAFE_PASSWORD=PASSWORD, PYTHONPATH=str(ROOT))
    env.pop("DATABASE_URL", None)
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--data", str(data), "--port", "0",
                             "--no-view", "--no-rerun", "--time-scale", "20"],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(x) for x in proc.stdout] + [lines.put(None)],
                     daemon=True).start()
    seen = []
    while True:
        try:
            line = lines.get(timeout=120)
        except queue.Empty:
            proc.kill()
            raise AssertionError("server did not start:\n" + "".join(seen)) from None
        if line is None:
            raise AssertionError("server exited:\n" + "".join(seen))
        seen.append(line)
        m = re.search(r"console: (http://[\d.]+:\d+)/console.html", line)
        if m:
            return proc, m.group(1)


def test_schemathesis_finds_no_server_error_and_no_undocumented_answer(tmp_path):
    proc, base = start_server(tmp_path / "data")
    try:
        with httpx.Client(base_url=base, timeout=30) as http:
            token = http.post("/api/login", json={"password": PASSWORD}).json()["token"]
            h = {"Authorization": f"Bearer {token}"}
            assert http.post("/api/participants", json=PERSON, headers=h).status_code == 201
        run = subprocess.run(
            [str(ST), "run", f"{base}/openapi.json", "--header", f"Authorization: Bearer {token}",
             "--checks", "all", "--exclude-checks", "positive_data_acceptance",
             "--exclude-path", "/api/logout", "--max-time", str(MAX_TIME_S), "--workers", "1",
             "--request-timeout", "30", "--generation-database", "none", "--no-color"],
            cwd=tmp_path, capture_output=True, text=True, timeout=MAX_TIME_S + 240, check=False)
        out = run.stdout + run.stderr
        assert run.returncode == 0, out[-12000:]
        assert "No issues found" in out or " passed" in out, out[-4000:]
        assert re.search(r"Tested: (\d+)", out) and int(re.search(r"Tested: (\d+)", out).group(1)) >= 25, out[-4000:]
    finally:
        proc.terminate()
        proc.wait(timeout=60)
