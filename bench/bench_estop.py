"""How long does the E-STOP take, alone and under each flood of issue 20? ``POST /api/estop``
timed twice from the request's send: to its HTTP answer, and to the zero command as the
robot receives it (SimLink's command call, the zero that stopped it for good); once on the
main server (``main``) and once on the E-STOP's own listener (``direct``,
app/web/estop_listener.py), which the console presses beside it.

The server runs here (uvicorn in a thread, the real app, SimLink at time scale 1, the viser
view on) while a paced 20 Hz teleop client keeps the robot moving, so each E-STOP has a
moving robot to stop. Each flood runs in its own process (as an attacker's machine would),
started before the E-STOPs and killed after:

* ``teleop``: one websocket sending ``{"deadman": true, "v": 0.5}`` as fast as it can;
* ``logins``: 200 concurrent wrong-password logins, again and again;
* ``health``: 50 concurrent clients polling ``GET /api/health``;
* ``viser``: one websocket to the 3D view sending camera messages as fast as it can.

Target (issue 20): p99 < 50 ms under every flood. Prints one table row per condition.

    python bench/bench_estop.py [--rounds 20] [--floods none teleop logins health viser] [--switch-ms 1]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "app"))  # the live server and robot-side helpers

import httpx  # noqa: E402
from browser_util import live_server  # noqa: E402
from estop_support import TeleopFlood, TimedSimLink, zero_run_start  # noqa: E402

PASSWORD = "bench-estop-password"

FLOOD = r"""
import asyncio, json, sys, time
kind, port, token, view_port = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[4])
base = f"http://127.0.0.1:{port}"

async def teleop():
    from websockets.asyncio.client import connect
    async with connect(f"ws://127.0.0.1:{port}/ws/teleop?token={token}", max_queue=None) as ws:
        async def drain():
            async for _ in ws:
                pass
        asyncio.create_task(drain())
        while True:
            await ws.send(json.dumps({"deadman": True, "v": 0.5, "omega": 0.0, "t": time.monotonic() * 1e3}))
            await asyncio.sleep(0)

async def logins():
    import httpx
    async with httpx.AsyncClient(base_url=base, timeout=60, limits=httpx.Limits(max_connections=200)) as c:
        while True:
            await asyncio.gather(*(c.post("/api/login", json={"password": f"guess-{i}"}) for i in range(200)),
                                 return_exceptions=True)

async def health():
    import httpx
    async with httpx.AsyncClient(base_url=base, timeout=60, limits=httpx.Limits(max_connections=50)) as c:
        async def one():
            while True:
                await c.get("/api/health")
        await asyncio.gather(*(one() for _ in range(50)))

async def view():
    import msgspec, viser
    from websockets.asyncio.client import connect
    cam = msgspec.msgpack.encode({"type": "ViewerCameraMessage", "wxyz": [1.0, 0, 0, 0],
                                  "position": [0, 0, 5.0], "fov": 1.0, "near": 0.01, "far": 100.0,
                                  "image_height": 480, "image_width": 640, "look_at": [0, 0, 0],
                                  "up_direction": [0, 0, 1.0]})
    async with connect(f"ws://127.0.0.1:{view_port}/", subprotocols=[f"viser-v{viser.__version__}"],
                       max_size=None, max_queue=None) as ws:
        async def drain():
            async for _ in ws:
                pass
        asyncio.create_task(drain())
        while True:
            await ws.send(cam)
            await asyncio.sleep(0)

print("flooding", flush=True)
asyncio.run({"teleop": teleop, "logins": logins, "health": health, "viser": view}[kind]())
"""


def pct(xs, q) -> float:
    return float(np.percentile(np.asarray(xs) * 1e3, q)) if xs else float("nan")


def measure(srv, link, token: str, rounds: int, url: str) -> tuple[list[float], list[float], int]:
    """``rounds`` E-STOPs at ``url``, each of a robot the paced teleop client keeps moving."""
    answers, zeros, missed = [], [], 0
    auth = {"Authorization": f"Bearer {token}"}
    with httpx.Client(base_url=url, timeout=60) as c, httpx.Client(base_url=srv.url, timeout=60) as main:
        for _ in range(rounds):
            t_wait = time.monotonic()
            while not any(v != 0.0 for t, v, _ in link.commands() if t > time.monotonic() - 0.1):
                if time.monotonic() - t_wait > 10:
                    break
                time.sleep(0.01)
            t0 = time.monotonic()
            r = c.post("/api/estop")
            answers.append(time.monotonic() - t0)
            assert r.status_code == 200, r.text
            time.sleep(0.3)
            zero = zero_run_start(link.commands(), t0)
            if zero is None:
                missed += 1
            else:
                zeros.append(zero - t0)
            main.post("/api/estop/clear", headers=auth)
            time.sleep(0.3)  # the driver's deadman held again
    return answers, zeros, missed


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--floods", nargs="+", default=["none", "teleop", "logins", "health", "viser"],
                    choices=["none", "teleop", "logins", "health", "viser"])
    ap.add_argument("--switch-ms", type=float, default=None,
                    help=f"sys.setswitchinterval [ms] for the server (default: leave it, "
                         f"{sys.getswitchinterval() * 1e3:g} ms)")
    args = ap.parse_args()
    if args.switch_ms is not None:
        sys.setswitchinterval(args.switch_ms / 1e3)
    link = TimedSimLink("facing", seed=0, time_scale=1.0)
    rows = []
    with tempfile.TemporaryDirectory() as tmp, \
            live_server(Path(tmp) / "data", password=PASSWORD, time_scale=1.0, link_factory=lambda c, s: link,
                        view=True, view_port=0, estop_port=0) as srv:
        token = httpx.post(f"{srv.url}/api/login", json={"password": PASSWORD}, timeout=30).json()["token"]
        view_port = srv.app.state.view.port
        with TeleopFlood(srv.port, token, v=0.3, hz=20.0):  # the experimenter driving
            for flood in args.floods:
                proc = None
                if flood != "none":
                    proc = subprocess.Popen([sys.executable, "-c", FLOOD, flood, str(srv.port), token,
                                             str(view_port)], cwd=ROOT, stdout=subprocess.PIPE,
                                            env={**os.environ, "PYTHONPATH": str(ROOT)}, text=True)
                    assert proc.stdout.readline().strip() == "flooding"
                    time.sleep(2.0)  # under way
                direct = f"http://127.0.0.1:{srv.app.state.estop_listener.port}"
                try:
                    for route, url in (("main", srv.url), ("direct", direct)):
                        answers, zeros, missed = measure(srv, link, token, args.rounds, url)
                        rows.append((flood, route, pct(answers, 50), pct(answers, 99), pct(zeros, 50),
                                     pct(zeros, 99), missed))
                finally:
                    if proc is not None:
                        proc.kill()
                        proc.wait(10)
                time.sleep(6.0 if flood == "logins" else 1.0)  # the login backoff to drain

    print(f"\nE-STOP latency, {args.rounds} E-STOPs per condition [ms] (target p99 < 50)")
    print(f"{'flood':<8} {'route':<7} {'answer p50':>10} {'answer p99':>10} {'zero p50':>9} {'zero p99':>9} "
          f"{'not zeroed':>10}")
    for flood, route, a50, a99, z50, z99, missed in rows:
        print(f"{flood:<8} {route:<7} {a50:>10.1f} {a99:>10.1f} {z50:>9.1f} {z99:>9.1f} {missed:>10d}")
    print(f"(switch interval {sys.getswitchinterval() * 1e3:g} ms)")
    print(f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    return 0


if __name__ == "__main__":
    threading.current_thread().name = "bench-estop"
    sys.exit(main())
