"""Does the live view slow the control loop? 50 Hz period jitter with the viser view
and the rerun recorder attached vs detached.

The loop is timed like ``app.control.loop.ControlLoop`` (sleep to a perf_counter deadline)
and runs ``nav_core.navigate`` on the facing scenario (robot and pedestrian walking at
each other in the 3.2 m hall), handing every tick to the sinks. "attached" adds a
started ``ViserView`` (field at 10 Hz, scene at 20 Hz) and a ``TrialRecorder``
writing a real .rrd; with ``--client`` (default) a websocket client in another
process receives everything viser sends, as a browser would (without rendering).
Jitter = |period − 20 ms|. Target: p99 < 2 ms either way.

    python bench/bench_view_jitter.py [--seconds 60] [--blocks 10] [--variant PTSFM]
                                      [--no-client] [--switch-ms 1]
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.control.ticks import TickRecord, TrialInfo  # noqa: E402
from app.recording.writer import TrialRecorder  # noqa: E402
from app.view.viser_view import ViserView  # noqa: E402
from nav_core import RobotState, navigate  # noqa: E402
from nav_core.dynamics import step_pose  # noqa: E402
from nav_core.params import Variant, params_for  # noqa: E402
from nav_core.scenarios import make_scenario  # noqa: E402
from robot_link.base import Health, Observation  # noqa: E402

RATE_HZ = 50.0
HEALTH = Health(True, True, False, 0.0, 0.0)

CLIENT = """
import sys
from websockets.sync.client import connect
n = 0
with connect(sys.argv[1], subprotocols=[sys.argv[2]], max_size=None, open_timeout=20) as ws:
    try:
        while True:
            n += len(ws.recv())
    except Exception:
        pass
print(n)
"""


def run_loop(seconds: float, variant: Variant, sinks: list) -> dict:
    """One trial-like run at 50 Hz; returns period/compute arrays [s]."""
    scenario = make_scenario("facing", rng=0)
    params = params_for(variant)
    robot = scenario.robot_state
    ped = np.array(scenario.ped_start, dtype=float)
    ped_vel = np.array([[-1.2, 0.0]])
    info = TrialInfo(1, "BENCH", "A", variant.value, params.as_dict(), True)
    for s in sinks:
        s.on_trial_start(info)
    dt = 1.0 / RATE_HZ
    n = int(seconds * RATE_HZ)
    periods, computes = np.zeros(n), np.zeros(n)
    deadline = time.perf_counter()
    last_start = None
    for k in range(n):
        deadline += dt
        delay = deadline - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        else:
            deadline = time.perf_counter()
        start = time.perf_counter()
        if last_start is not None:
            periods[k] = start - last_start
        last_start = start
        t = k * dt
        out = navigate(robot, ped, ped_vel, scenario.walls, scenario.robot_goal, params, variant, dt)
        obs = Observation(t=t, robot=robot, ped_pos=ped.copy(), ped_vel=ped_vel.copy(),
                          ped_ids=np.array([1]), walls=scenario.walls, goal=scenario.robot_goal,
                          stamp_odom=t, stamp_peds=t, stamp_walls=t)
        rec = TickRecord(t, obs, out, out.v_cmd, out.omega_cmd, "trial", HEALTH,
                         time.perf_counter() - start, periods[k], 1)
        for s in sinks:
            s.on_tick(rec)
        x, y, th = step_pose(robot.x, robot.y, robot.theta, out.v_cmd, out.omega_cmd, dt)
        robot = RobotState(x, y, th, out.v_cmd, out.omega_cmd)
        ped = ped + ped_vel * dt
        if ped[0, 0] < robot.x - 3.0:  # passed: start the encounter again
            robot = scenario.robot_state
            ped = np.array(scenario.ped_start, dtype=float)
        computes[k] = time.perf_counter() - start
    for s in sinks:
        s.on_trial_end(info, "finished", None)
    return {"period": periods[1:], "compute": computes[1:]}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="per condition")
    ap.add_argument("--blocks", type=int, default=10,
                    help="conditions alternate in this many blocks (spreads machine noise)")
    ap.add_argument("--variant", default="PTSFM", choices=[v.value for v in Variant])
    ap.add_argument("--no-client", dest="client", action="store_false")
    ap.add_argument("--switch-ms", type=float, default=None,
                    help="sys.setswitchinterval for the whole run [ms] (default: leave it, "
                         f"{sys.getswitchinterval() * 1e3:g} ms)")
    ap.add_argument("--rt", action="store_true",
                    help="run the loop thread SCHED_FIFO (needs the privilege): removes other "
                         "processes' scheduling noise, leaving this process's own threads")
    args = ap.parse_args(argv)
    if args.switch_ms is not None:
        sys.setswitchinterval(args.switch_ms / 1e3)
    variant = Variant(args.variant)

    import viser

    view = ViserView("127.0.0.1", free_port(), variant=variant, params=params_for(variant)).start()
    client = None
    if args.client:
        client = subprocess.Popen([sys.executable, "-c", CLIENT, f"ws://127.0.0.1:{view.port}",
                                   f"viser-v{viser.__version__}"], stdout=subprocess.PIPE, text=True)
        time.sleep(2.0)
    block = args.seconds / args.blocks
    results: dict[str, dict[str, list]] = {}
    attached_wall, fields, frames = 0.0, 0, 0
    cpu: dict[str, float] = {}
    wall: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        recorder = TrialRecorder(tmp).start()
        if args.rt:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        conditions = {"detached": [], "attached": [view, recorder]}
        for _ in range(args.blocks):
            for name, sinks in conditions.items():
                t0, f0, d0 = time.monotonic(), view.fields_computed, view.frames_drawn
                cpu0 = time.process_time()
                r = run_loop(block, variant, sinks)
                cpu[name] = cpu.get(name, 0.0) + time.process_time() - cpu0
                wall[name] = wall.get(name, 0.0) + time.monotonic() - t0
                if sinks:
                    attached_wall += time.monotonic() - t0
                    fields += view.fields_computed - f0
                    frames += view.frames_drawn - d0
                acc = results.setdefault(name, {"period": [], "compute": []})
                acc["period"].append(r["period"])
                acc["compute"].append(r["compute"])
        recorder.stop()
        rrd = Path(tmp) / "1.rrd"
        rrd_mb = rrd.stat().st_size / 1e6 if rrd.exists() else float("nan")
    view.stop()
    received = None
    if client is not None:
        try:
            received = int((client.communicate(timeout=10)[0] or "0").strip() or 0)
        except (subprocess.TimeoutExpired, ValueError):
            client.kill()

    nominal = 1.0 / RATE_HZ
    print(f"50 Hz loop, navigate({variant.value}) on the facing scenario, {args.seconds:g} s "
          f"per condition in {args.blocks} alternating blocks, switch interval "
          f"{sys.getswitchinterval() * 1e3:g} ms{', loop thread SCHED_FIFO' if args.rt else ''}")
    print(f"{'condition':<10} {'period p50':>11} {'p99':>8} {'jitter p50':>11} {'p99':>8} "
          f"{'max':>8} {'block p99 range':>16} {'compute p50':>12} {'p99':>8}   [ms]   CPU")
    worst = 0.0
    for name, r in results.items():
        period, compute = np.concatenate(r["period"]), np.concatenate(r["compute"])
        p, c = period * 1e3, compute * 1e3
        j = np.abs(period - nominal) * 1e3
        worst = max(worst, float(np.percentile(j, 99)))
        # Spread of the per-block p99: how much of the difference is this machine's noise.
        blocks = [np.percentile(np.abs(b - nominal), 99) * 1e3 for b in r["period"]]
        spread = f"{min(blocks):.2f}–{max(blocks):.2f}"
        print(f"{name:<10} {np.percentile(p, 50):>11.3f} {np.percentile(p, 99):>8.3f} "
              f"{np.percentile(j, 50):>11.3f} {np.percentile(j, 99):>8.3f} {j.max():>8.3f} "
              f"{spread:>16} {np.percentile(c, 50):>12.3f} {np.percentile(c, 99):>8.3f}"
              f"   {100 * cpu[name] / wall[name]:4.0f} %")
    print(f"attached: field {fields / attached_wall:.1f} Hz, scene {frames / attached_wall:.1f} Hz, "
          f"last recording {rrd_mb:.2f} MB"
          + (f", websocket client received {received / 1e6:.1f} MB" if received else ""))
    print(f"target jitter p99 < 2 ms: {'met' if worst < 2.0 else 'NOT met'} (worst {worst:.3f} ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
