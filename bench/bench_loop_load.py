"""Does web traffic perturb the 50 Hz control loop? Loop jitter p99 and telemetry rate
before and during 20 HTTP clients + 5 telemetry websockets (issue 20, item 9).

The server runs here as ``pedsafe serve`` runs it (the real app under uvicorn, the control
loop in its thread, SimLink at time scale 1, viser view and rerun off). The load runs in
its own process: 20 clients polling ``GET /api/status`` and 5 telemetry websockets at
their nominal 20 Hz, each counting the messages it receives. Jitter = |period - 20 ms|
over the loop's own last ``window`` ticks (app/control/timing.py). Target: jitter p99
< 2 ms, telemetry at its nominal 20 Hz during the load.

``--rps``: the 20 clients' total request rate (the issue's load was 47/s; 0: as fast as
answered, about 140/s here). ``--realtime PRIO``: as ``pedsafe serve --realtime``, the
world's and the loop's threads at SCHED_FIFO. ``--alone``: the same loop and simulated world
also run in a process of their own during the load (no web server in it), to show what
isolating the loop would give. ``--switch-ms``: ``sys.setswitchinterval`` for the run
(Python's default 5 ms); 1 ms and 0.5 ms gave no steady gain in repeated runs.

Measured 2026-12-18 on this project's 2-core machine, nothing else running (load average
0.4-0.8), ``--seconds 10 --rps 47 --alone``; jitter p99 [ms]:

| | idle (one telemetry socket) | 47 req/s + 5 sockets | the loop in its own process, same load |
|---|---|---|---|
| real-time off (default) | 1.35 / 1.05 | 9.72 | 3.26 |
| ``--realtime 10`` | 0.39 / 0.77 | 3.07 | 0.28 |

Telemetry: 20.0-20.1 Hz idle, 19.3-19.5 Hz received during the load (the load's own
process is busy). With a console's load the loop keeps its jitter near 1 ms. Under the
flood, real-time priority cuts it threefold, and what is left is the web server holding the
GIL: its thread is ordinary, so while it holds the GIL and waits for a core the loop waits
too. Only the loop in a process of its own, at real-time priority, meets the 2 ms target
(0.28 ms): that is the next step (the console would talk to it as perception's process is
talked to, and the tick records come back for the sinks). py-spy under this load found the
telemetry sockets' percentiles taking a third of the server's event loop; they are now
computed at most every 0.1 s (app/control/timing.py).

    python bench/bench_loop_load.py [--seconds 10] [--rps 47] [--realtime 10] [--alone] [--switch-ms 5]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import httpx  # noqa: E402

from robot_link.sim_link import SimLink  # noqa: E402
from tests.app.browser_util import live_server  # noqa: E402

PASSWORD = "bench-loop-load-password"

LOAD = r"""
import asyncio, json, sys, time
port, token, seconds, rps = int(sys.argv[1]), sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
base = f"http://127.0.0.1:{port}"
counts, requests = [0] * 5, [0]

async def http_client(c, stop):
    gap = 20 / rps if rps > 0 else 0.0  # each of the 20 clients' share of the rate
    due = time.monotonic()
    while time.monotonic() < stop:
        await c.get("/api/status", headers={"Authorization": f"Bearer {token}"})
        requests[0] += 1
        due += gap
        await asyncio.sleep(max(0.0, due - time.monotonic()))

async def telemetry(i, stop):
    from websockets.asyncio.client import connect
    async with connect(f"ws://127.0.0.1:{port}/ws/telemetry?token={token}&hz=20", max_size=None) as ws:
        while time.monotonic() < stop:
            try:
                await asyncio.wait_for(ws.recv(), timeout=max(0.01, stop - time.monotonic()))
                counts[i] += 1
            except asyncio.TimeoutError:
                break

async def main():
    import httpx
    async with httpx.AsyncClient(base_url=base, timeout=60, limits=httpx.Limits(max_connections=20)) as c:
        await c.get("/api/health")
        t0 = time.monotonic()
        stop = t0 + seconds
        await asyncio.gather(*(http_client(c, stop) for _ in range(20)), *(telemetry(i, stop) for i in range(5)))
        dt = time.monotonic() - t0
    print(json.dumps({"telemetry_hz": [n / dt for n in counts], "requests_per_s": requests[0] / dt}), flush=True)

asyncio.run(main())
"""

IDLE = r"""
import asyncio, json, sys, time
port, token, seconds = int(sys.argv[1]), sys.argv[2], float(sys.argv[3])

async def main():
    from websockets.asyncio.client import connect
    n = 0
    async with connect(f"ws://127.0.0.1:{port}/ws/telemetry?token={token}&hz=20", max_size=None) as ws:
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            await ws.recv()
            n += 1
        dt = time.monotonic() - t0
    print(json.dumps({"telemetry_hz": [n / dt], "requests_per_s": 0.0}), flush=True)

asyncio.run(main())
"""


ALONE = r"""
import json, sys
from app.control.loop import ControlLoop
from app.control.timing import LoopStats
from robot_link.sim_link import SimLink
link = SimLink("facing", seed=0, time_scale=1.0, realtime_priority=int(sys.argv[1]))
loop = ControlLoop(link)
loop.start()
print("ready", flush=True)
sys.stdin.readline()  # the load starts: count from here ...
loop.stats = LoopStats(loop.wall_period, window=100_000)
sys.stdin.readline()  # ... to the load's end
print(json.dumps(loop.stats.snapshot()), flush=True)
loop.stop()
link.close()
"""


def phase(srv, token: str, seconds: float, script: str, rps: float = 0.0) -> dict:
    """Run ``script`` (the load, or one telemetry client alone) for ``seconds``; the loop's
    stats over the ticks of that time."""
    lab = srv.lab
    ticks0, over0 = lab.loop.stats.ticks, lab.loop.stats.overruns
    out = subprocess.run([sys.executable, "-c", script, str(srv.port), token, str(seconds), str(rps)], cwd=ROOT,
                         capture_output=True, text=True, timeout=seconds + 120,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    if out.returncode != 0:
        raise RuntimeError(out.stderr)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    snap = lab.loop.stats.snapshot()
    got.update(jitter_p99_ms=snap["jitter_p99_ms"], period_p99_ms=snap["period_p99_ms"],
               ticks=lab.loop.stats.ticks - ticks0, overruns=lab.loop.stats.overruns - over0)
    return got


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="each phase (the loop's stats window is 10 s)")
    ap.add_argument("--switch-ms", type=float, default=None,
                    help=f"sys.setswitchinterval [ms] (default: leave it, {sys.getswitchinterval() * 1e3:g} ms)")
    ap.add_argument("--rps", type=float, default=0.0,
                    help="the 20 clients' total request rate [1/s] (0: as fast as answered; "
                         "the issue measured 47)")
    ap.add_argument("--realtime", type=int, default=0, metavar="PRIO",
                    help="as `pedsafe serve --realtime PRIO`: the world's and the loop's threads at "
                         "SCHED_FIFO (needs CAP_SYS_NICE; 0: off, the default)")
    ap.add_argument("--alone", action="store_true",
                    help="also run the same loop and simulated world in a process of their own "
                         "during the load (what isolating the loop from the web server would give)")
    args = ap.parse_args()
    if args.switch_ms is not None:
        sys.setswitchinterval(args.switch_ms / 1e3)
    link = SimLink("facing", seed=0, time_scale=1.0, realtime_priority=args.realtime)
    with tempfile.TemporaryDirectory() as tmp, \
            live_server(Path(tmp) / "data", password=PASSWORD, time_scale=1.0, link_factory=lambda c, s: link) as srv:
        token = httpx.post(f"{srv.url}/api/login", json={"password": PASSWORD}, timeout=30).json()["token"]
        time.sleep(2.0)
        rows = [("before", phase(srv, token, args.seconds, IDLE))]
        alone = None
        if args.alone:  # the same loop in a process of its own, its ticks counted over the load
            alone = subprocess.Popen([sys.executable, "-c", ALONE, str(args.realtime)], cwd=ROOT,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                     env={**os.environ, "PYTHONPATH": str(ROOT)})
            assert alone.stdin is not None and alone.stdout is not None
            if alone.stdout.readline().strip() != "ready":
                raise RuntimeError("the loop's own process did not start")
            alone.stdin.write("go\n")
            alone.stdin.flush()
        rows.append(("during", phase(srv, token, args.seconds, LOAD, args.rps)))
        if alone is not None:
            out, _ = alone.communicate("end\n", timeout=120)
            snap = json.loads(out.strip().splitlines()[-1])
            rows.append(("during, loop in its own process", {
                "requests_per_s": rows[-1][1]["requests_per_s"], "telemetry_hz": [math.nan],
                "jitter_p99_ms": snap["jitter_p99_ms"], "period_p99_ms": snap["period_p99_ms"],
                "ticks": snap["ticks"], "overruns": snap["overruns"]}))
        rows.append(("after", phase(srv, token, args.seconds, IDLE)))
    rt = link.realtime.as_dict()
    print(f"\nControl loop at 50 Hz (time scale 1) vs web load; switch interval "
          f"{sys.getswitchinterval() * 1e3:g} ms; real-time "
          + (f"SCHED_FIFO {rt['priority']} on {', '.join(rt['threads'])}" if rt["threads"]
             else f"off{' (refused: ' + rt['refused'] + ')' if rt['refused'] else ''}")
          + " (target: jitter p99 < 2 ms, telemetry 20 Hz)")
    w = max(len(name) for name, _ in rows)
    print(f"{'phase':<{w}} {'req/s':>6} {'jitter p99 ms':>13} {'period p99 ms':>13} {'ticks':>6} {'overruns':>8} "
          f"{'telemetry Hz (min/mean)':>24}")
    for name, r in rows:
        hz = r["telemetry_hz"]
        print(f"{name:<{w}} {r['requests_per_s']:>6.0f} {r['jitter_p99_ms']:>13.2f} {r['period_p99_ms']:>13.2f} "
              f"{r['ticks']:>6d} {r['overruns']:>8d} "
              + (f"{'—':>11} / —" if all(math.isnan(h) for h in hz) else
                 f"{min(hz):>11.1f} / {sum(hz) / len(hz):<10.1f}"))
    print(f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
