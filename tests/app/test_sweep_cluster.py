"""``pedsafe sweep --ray auto`` on an existing Ray cluster gives the local pool's files.

The cluster is real: ``ray start --head`` on the loopback in the foreground (``--block``),
as an operator starts a head node, its workers importing pedsafe from this checkout. The
sweep CLI runs in its own process (as a user runs it next to the cluster) and joins the
cluster through ``auto`` (the address ``ray start`` leaves for this machine's clients).
Stopping the ``ray start --block`` process takes the cluster's processes down with it, so
other Ray instances on the machine are left alone (``ray stop`` would kill them all).

It joins the same cluster through ``ray://127.0.0.1:PORT`` too (Ray Client: the sweep's
driver then runs on the cluster, its results streamed back over gRPC). The client server's
port is one the OS handed out, outside the range Ray keeps for its workers (10002-19999:
a client port inside it makes ``ray start`` refuse).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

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


def two_free_ports() -> tuple[int, int]:
    """Two distinct ports free on the loopback now (both held open while asked for)."""
    with socket.socket() as a, socket.socket() as b:
        a.bind(("127.0.0.1", 0))
        b.bind(("127.0.0.1", 0))
        return a.getsockname()[1], b.getsockname()[1]


def accepts(port: int) -> bool:
    """Whether something listens on ``port`` (the head's Ray Client server, once it is up)."""
    with socket.socket() as s:
        s.settimeout(1.0)
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.fixture
def cluster(tmp_path):
    port, client_port = two_free_ports()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("RAY_ADDRESS", None)
    log = (tmp_path / "ray-head.log").open("w")
    head = subprocess.Popen([str(RAY), "start", "--head", "--block", f"--port={port}",
                             f"--ray-client-server-port={client_port}", "--node-ip-address=127.0.0.1",
                             "--num-cpus=2", "--include-dashboard=false", "--disable-usage-stats"],
                            cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 240  # a loaded machine: Ray's own start-up takes 15-30 s
        while "Ray runtime started" not in (tmp_path / "ray-head.log").read_text() or not accepts(client_port):
            assert head.poll() is None and time.monotonic() < deadline, (tmp_path / "ray-head.log").read_text()
            time.sleep(0.5)
        yield client_port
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
    sweep(spec, tmp_path / "client", "--ray", f"ray://127.0.0.1:{cluster}")
    for name in ("trials.parquet", "points.parquet"):
        pool = (tmp_path / "pool" / name).read_bytes()
        assert pool == (tmp_path / "cluster" / name).read_bytes(), name
        assert pool == (tmp_path / "client" / name).read_bytes(), name
