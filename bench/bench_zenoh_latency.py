"""Sensor-to-command latency over zenoh loopback, and the control loop's period jitter.

    .venv/bin/python bench/bench_zenoh_latency.py [--variant PSFM] [--ticks 500] [--seed 3]
                                                  [--perception process|thread] [--realtime N]
                                                  [--runs N]

The robot is ``pedsafe emulate`` in its own process (a zenoh router on a free loopback
port, as zenoh-bridge-ros2dds would be); this process runs ZenohLink (client) with the
perception pipeline and the ControlLoop, navigating a live facing trial (the pedestrian
walking toward the robot, both cameras and the lidar streaming). Two phases, one trial
each, the loop on its own thread as ``pedsafe serve`` runs it:

1. odometry-synced (the default): each tick runs as soon as an odometry sample arrives,
   so the latency is the pipeline's: sample -> emulator encode + publish -> zenoh ->
   decode -> observe + navigate -> cmd_vel published. Target: p99 < 5 ms.
2. free-running 50 Hz (``sync_to_odometry=False``): the same plus the 0-20 ms phase
   between the two unsynchronized 50 Hz clocks.

The target's figure is exact here: robot and link share this machine's monotonic clock,
so each command's publish time minus its odometry's sample time (the header stamp less the
emulator's epoch offset, ``ZenohLink.stamp_lags``) is the whole latency. The link's own
per-command figures follow (``ZenohLink.latency()``, what the console shows on a real
robot, whose clock is not ours: from the sample time mapped onto this machine's clock,
which leaves out the smallest transport delay seen, and from the odometry's arrival, to
cmd_vel published), then the robot's (the emulator: from its newest odometry sample when
the cmd_vel arrives - the same sample when the loop is synced, a newer one, so less, when
it is not).
``--perception thread`` shows what running perception in this process costs (its lidar
work holds the GIL). ``--realtime N`` (default: robot.toml ``[realtime] priority``) is the
SCHED_FIFO priority of the link's path and of the emulated base (``--realtime 0``: both off,
as on a machine without CAP_SYS_NICE).

Two rows say how far to trust the figures: the machine's own wake-up lateness from a 1 ms
sleep at that priority, measured before the bench starts (every hop of the path is such a
wake-up, so its p99 is a floor under the path's), and a line if a phase's trial ended
early (e.g. aborted on a stale sensor): its figures are then partly of a robot standing
still, and the verdict says the target is missed.

A p99 over 500 commands moves by milliseconds from one minute to the next on a shared or
virtual machine, so ``--runs N`` repeats the odometry-synced phase N times (a fresh trial
each) and the verdict says in how many runs the target was met, with one row per run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.control.loop import ControlLoop, TrialPlan  # noqa: E402
from app.control.ticks import TrialInfo  # noqa: E402
from app.control.trial_run import COUNTDOWN_S  # noqa: E402
from nav_core.params import Variant, params_for  # noqa: E402
from robot_link.config import PerceptionSettings, RealtimeSettings, load_config  # noqa: E402
from robot_link.emulator.node import control  # noqa: E402
from robot_link.realtime import promote  # noqa: E402
from robot_link.zenoh.link import LATENCY_WINDOW, open_link  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pct(a, q):
    a = np.asarray(a, dtype=float)
    return float(np.percentile(a, q)) * 1e3 if a.size else float("nan")


def session(port: int) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def wakeup_overshoot(priority: int, n: int = 1000) -> list[float]:
    """How late this machine wakes a thread from a 1 ms sleep [s], n times, on a thread at
    SCHED_FIFO ``priority`` (0: ordinary): the floor under every hop of the measured path,
    each of which is such a wake-up (the emulator's step, zenoh's receive, the callback,
    the control loop)."""
    late: list[float] = []

    def probe() -> None:
        promote(priority)
        for _ in range(n):
            t = time.perf_counter()
            time.sleep(0.001)
            late.append(time.perf_counter() - t - 0.001)

    th = threading.Thread(target=probe, name="bench-wakeup-probe")
    th.start()
    th.join()
    return late


def run_phase(link, sess, variant: Variant, tid: int, ticks: int, sync: bool) -> dict:
    """One trial with the loop on its thread; the figures of its last ``ticks`` commands."""
    control(sess, "reset")
    ended: list[dict] = []  # a trial that ended before the phase did: its figures are not a trial's
    loop = ControlLoop(link, [], sync_to_odometry=sync,
                       on_event=lambda kind, _tid, data: ended.append(data) if kind == "ended" else None)
    loop.start()
    try:
        while not link.health().ok:
            time.sleep(0.05)
        info = TrialInfo(trial_id=tid, participant_code="bench", variant_code="A", variant=variant.value,
                         params={}, simulated=False)
        loop.arm(TrialPlan(tid, info, variant, params_for(variant), timeout_s=60.0))
        loop.begin_countdown(tid)
        # At least the link's whole window (its figures are of its last 500 commands), so none
        # of them is from the phase before.
        time.sleep(max(COUNTDOWN_S + ticks / 50.0, LATENCY_WINDOW / 50.0) + 0.2)
        link_stats = link.stats()
        lags = link.stamp_lags()[-ticks:]
        robot = control(sess, "state")
        loop_stats = loop.stats.snapshot()
        early = list(ended)
        loop.cancel(tid, "bench phase over")
    finally:
        loop.stop()
    # header stamp = the emulator's monotonic sample time + its epoch offset
    return {"link": link_stats, "exact": lags + robot["epoch_offset"],
            "robot_sample": robot["cmd_sample_latency"][-ticks:],
            "robot_publish": robot["cmd_latency"][-ticks:], "loop": loop_stats, "emulator": robot["loop"],
            "ended": early[0] if early else None}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", default="PSFM", choices=[v.value for v in Variant])
    ap.add_argument("--ticks", type=int, default=LATENCY_WINDOW,
                    help=f"ticks per phase (50 per second; at most {LATENCY_WINDOW}, the link's window)")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--lidar-rays", type=int, default=4000, help="rays per emulated scan (CPU of the lidar pipeline)")
    ap.add_argument("--perception", choices=("process", "thread"), default="process",
                    help="where perception runs (robot.toml [perception] process; default: its own process)")
    ap.add_argument("--perception-nice", type=int, default=None, metavar="N",
                    help="the perception process's niceness (robot.toml [perception] nice; default: the file's)")
    ap.add_argument("--realtime", type=int, default=None, metavar="N",
                    help="SCHED_FIFO priority of the link's path and the emulator (0: off; default: robot.toml's)")
    ap.add_argument("--runs", type=int, default=1, metavar="N",
                    help="odometry-synced phases to run, a trial each (default 1; ~14 s each)")
    args = ap.parse_args()
    if not 10 <= args.ticks <= LATENCY_WINDOW:
        ap.error(f"--ticks: expected 10..{LATENCY_WINDOW}, got {args.ticks}")
    if not 1 <= args.runs <= 100:
        ap.error(f"--runs: expected 1..100, got {args.runs}")
    if args.realtime is not None and not 0 <= args.realtime <= 99:
        ap.error(f"--realtime: expected 0..99 (0: off), got {args.realtime}")
    variant = Variant(args.variant)

    port = free_port()
    cfg = load_config().with_zenoh(mode="client", connect=(f"tcp/127.0.0.1:{port}",), listen=())
    rt = cfg.realtime.priority if args.realtime is None else args.realtime
    nice = cfg.perception.nice if args.perception_nice is None else args.perception_nice
    cfg = replace(cfg, perception=PerceptionSettings(process=args.perception == "process", nice=nice),
                  realtime=RealtimeSettings(rt))
    idle_wake = wakeup_overshoot(rt)  # before anything of the bench runs
    emu = subprocess.Popen([sys.executable, "-m", "app.cli", "emulate", "--seed", str(args.seed),
                            "--listen", f"tcp/127.0.0.1:{port}", "--lidar-rays", str(args.lidar_rays),
                            "--realtime", str(rt)], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        emu.stdout.readline()
        link = open_link(cfg, goal=(30.0, 0.0))
        sess = session(port)
        time.sleep(0.5)
        synced = [run_phase(link, sess, variant, 1 + i, args.ticks, True) for i in range(args.runs)]
        phases = [("odometry-synced", synced[0]),
                  ("free-running 50 Hz", run_phase(link, sess, variant, args.runs + 1, args.ticks, False))]
        link.close()
        sess.close()
    finally:
        emu.terminate()
        emu.wait(timeout=30)

    print(f"\nzenoh loopback latency: robot = `pedsafe emulate` (own process, router), link = ZenohLink + "
          f"perception in a {args.perception}"
          f"{f' (nice {nice})' if args.perception == 'process' else ''} + ControlLoop on its thread, "
          f"variant {variant.value}, "
          f"{args.ticks} commands per phase, {args.lidar_rays} lidar rays\n")
    realtime = phases[0][1]["link"]["realtime"]
    print(f"real-time: {'off' if not rt else f'SCHED_FIFO {rt} on the link threads ' + ', '.join(realtime['threads'])}"
          f"{' - REFUSED: ' + realtime['refused'] if realtime['refused'] else ''}"
          f"{f'; the emulator at SCHED_FIFO {rt}' if rt else ''}\n")
    print(f"{'measure':64s} {'p50 ms':>8s} {'p99 ms':>8s}  target")
    for name, r in phases:
        s, lp = r["link"], r["loop"]
        rows = [
            (f"{name}: odom sample -> cmd_vel publish (one clock)", pct(r["exact"], 50), pct(r["exact"], 99),
             "p99 < 5"),
            ("  the same, as the link shows it (least delay unseen)", s.get("sample_to_cmd_p50_ms"),
             s.get("sample_to_cmd_p99_ms"), ""),
            ("  odom arrival -> cmd_vel publish (link)", s.get("arrival_to_cmd_p50_ms"),
             s.get("arrival_to_cmd_p99_ms"), ""),
            ("  odom sample -> cmd_vel at the robot (emulator)", pct(r["robot_sample"], 50),
             pct(r["robot_sample"], 99), ""),
            ("  odom publish -> cmd_vel at the robot (emulator)", pct(r["robot_publish"], 50),
             pct(r["robot_publish"], 99), ""),
            ("  loop period", lp["period_p50_ms"], lp["period_p99_ms"], f"nominal {lp['nominal_period_ms']:g}"),
            ("  loop jitter |period - 20 ms|", None, lp["jitter_p99_ms"], ""),
            ("  compute per tick", lp["compute_p50_ms"], lp["compute_p99_ms"],
             f"overruns {lp['overruns']} of {lp['ticks']}"),
        ]
        for label, p50, p99, target in rows:
            f = lambda x: f"{x:8.3f}" if x is not None else f"{'':8s}"  # noqa: E731
            print(f"{label:64s} {f(p50)} {f(p99)}  {target}")
        if r["ended"]:
            e = r["ended"]
            print(f"  THE TRIAL ENDED {e['elapsed']:.1f} s in ({e['state']}: {e['reason']}): "
                  "the figures above are partly of a robot standing still")
    print(f"{'machine: 1 ms sleep, wake-up lateness (idle, ' + (f'SCHED_FIFO {rt})' if rt else 'ordinary)'):64s} "
          f"{pct(idle_wake, 50):8.3f} {pct(idle_wake, 99):8.3f}")
    emu_loop = phases[-1][1]["emulator"]
    if emu_loop:
        print(f"{'emulator: odom sample -> on the wire':64s} {emu_loop['odom_out_p50_ms']:8.3f}"
              f" {emu_loop['odom_out_p99_ms']:8.3f}")
        print(f"{'emulator: tick period':64s} {emu_loop['period_p50_ms']:8.3f} {emu_loop['period_p99_ms']:8.3f}"
              f"  (CPU per tick p50 {emu_loop['cpu_p50_ms']:.2f} ms)")
    met = [meets(r) for r in synced]
    if args.runs > 1:
        print(f"\n{'odometry-synced run':22s} {'p50 ms':>8s} {'p99 ms':>8s} {'compute p99 ms':>15s}  trial")
        for i, r in enumerate(synced, 1):
            e = r["ended"]
            print(f"{i:<22d} {pct(r['exact'], 50):8.3f} {pct(r['exact'], 99):8.3f} "
                  f"{r['loop']['compute_p99_ms']:15.3f}  {'ran through' if e is None else 'ENDED: ' + e['reason']}")
    p99s = sorted(pct(r["exact"], 99) if len(r["exact"]) else math.inf for r in synced)
    every = f" in all {len(met)} runs" if len(met) > 1 else ""
    verdict = (f"meets the 5 ms target{every}" if all(met) else f"MISSES the 5 ms target{every}" if not any(met)
               else f"meets the 5 ms target in {sum(met)} of {len(met)} runs")
    spread = f" (p99 median {float(np.median(p99s)):.1f} ms, worst {p99s[-1]:.1f} ms)" if len(met) > 1 else ""
    print(f"\nsensor-to-command p99 (odometry-synced) {verdict} on this machine{spread} "
          f"(load average {', '.join(f'{x:.1f}' for x in os.getloadavg())})")
    return 0


def meets(phase: dict) -> bool:
    """A phase met the target: sample-to-command p99 under 5 ms, its trial running throughout."""
    return len(phase["exact"]) > 0 and pct(phase["exact"], 99) < 5.0 and phase["ended"] is None


if __name__ == "__main__":
    sys.exit(main())
