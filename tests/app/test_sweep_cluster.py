"""``pedsafe sweep --ray auto`` on an existing Ray cluster gives the local pool's files.

The cluster is real: ``ray start --head`` on the loopback in the foreground (``--block``),
as an operator starts a head node, its workers importing pedsafe from this checkout. The
sweep CLI runs in its own process (as a user runs it next to the cluster) and joins the
cluster through ``auto`` (the address ``ray start`` leaves for this machine's clients).
Stopping the ``ray start --block`` process takes the cluster's processes down with it, so
other Ray instances on the machine are left alone (``ray stop`` would kill them all).

``ray://HOST:PORT`` (Ray Client) goes through the same ``ray.init(address=...)`` call. It is
not run here: on this 2-core machine the same sweep through ``ray://`` wrote the local
pool's files byte for byte when run alone, but in a whole-suite run the head's per-client
server failed to start ("SpecificServer startup failed"), which is Ray's to explain.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.app.apptest_support import free_port
from tests.app.test_sweep_ray import SPEC  # the same two-point sweep as the local Ray test

ROOT = Path(__file__).resolve().parents[2]
RAY = Path(sys.executable).with_name("ray")
pytestmark = pytest.mark.timeout(900)


def sweep(spec: Path, out: Path, *flags: str) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("RAY_ADDRESS", None)
    r = subprocess.run([sys.executable, "-m", "app.cli", "sweep", str(spec), "--out", str(out), "--no-report",
                        *flags], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]


@pytest.fixture
def cluster(tmp_path):
    port = free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("RAY_ADDRESS", None)
    log = (tmp_path / "ray-head.log").open("w")
    head = subprocess.Popen([str(RAY), "start", "--head", "--block", f"--port={port}", "--node-ip-address=127.0.0.1",
                             "--num-cpus=2", "--include-dashboard=false", "--disable-usage-stats"],
                            cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 240  # a loaded machine: Ray's own start-up takes 15-30 s
        while "Ray runtime started" not in (tmp_path / "ray-head.log").read_text():
            assert head.poll() is None and time.monotonic() < deadline, (tmp_path / "ray-head.log").read_text()
            time.sleep(0.5)
        yield port
    finally:
        head.send_signal(signal.SIGTERM)  # --block: it stops the processes it started
        try:
            head.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)
        log.close()


def test_a_sweep_on_an_existing_cluster_writes_the_local_pools_files(cluster, tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    sweep(spec, tmp_path / "pool", "--workers", "2")
    sweep(spec, tmp_path / "cluster", "--ray", "auto")
    for name in ("trials.parquet", "points.parquet"):
        assert (tmp_path / "pool" / name).read_bytes() == (tmp_path / "cluster" / name).read_bytes(), name
