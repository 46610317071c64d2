"""Sensor-to-command latency over zenoh loopback, and the control loop's period jitter.

    .venv/bin/python bench/bench_zenoh_latency.py [--variant PSFM] [--ticks 500] [--seed 3]

The robot is ``pedsafe emulate`` in its own process (a zenoh router on a free loopback
port, as zenoh-bridge-ros2dds would be); this process runs ZenohLink (client) with the
perception pipeline and the ControlLoop, navigating a live facing trial (the pedestrian
walking toward the robot, both cameras and the lidar streaming).

1. Event-driven: each odometry sample triggers one control tick as soon as the link has
   it, so the latency is the pipeline's: sample time (the odometry header, mapped onto
   this machine's monotonic clock) -> emulator encode + publish -> zenoh -> decode ->
   observe + navigate -> cmd_vel published (``--perception thread`` shows what running
   perception in this process costs: its lidar work holds the GIL). Also the round trip the robot sees:
   odometry publish -> cmd_vel arrival at the emulator. Target: p99 < 5 ms.
2. Periodic, as `pedsafe serve` runs it: the loop ticks at 50 Hz on its own; the newest
   odometry sample's age when the command goes out (includes the 0-20 ms phase between
   the two unsynchronized 50 Hz clocks), the loop's period and its jitter |period - 20 ms|,
   and the compute time per tick.
"""

from __future__ import annotations

import argparse
import json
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

from app.control import ControlLoop, TrialPlan  # noqa: E402
from app.ticks import TrialInfo  # noqa: E402
from nav_core.params import Variant, params_for  # noqa: E402
from robot_link import msgs  # noqa: E402
from robot_link.emulator_node import control  # noqa: E402
from robot_link.topics import PerceptionSettings, load_config  # noqa: E402
from robot_link.zenoh_link import open_link  # noqa: E402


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


class OdomWatch:
    """This process's own view of the odometry stream: header stamps on the monotonic clock."""

    def __init__(self, sess: zenoh.Session) -> None:
        self.samples: list[float] = []  # sample time, monotonic [s]
        self.new = threading.Event()
        sess.declare_subscriber("odom", self._on)

    def _on(self, sample) -> None:
        stamp = msgs.decode_odometry(sample.payload.to_bytes()).stamp
        self.samples.append(stamp - (time.time() - time.monotonic()))  # the emulator stamps epoch time
        self.new.set()


def trial(loop: ControlLoop, link, variant: Variant, tid: int) -> None:
    info = TrialInfo(trial_id=tid, participant_code="bench", variant_code="A", variant=variant.value,
                     params={}, simulated=False)
    while not link.health().ok:
        time.sleep(0.05)
    loop.arm(TrialPlan(tid, info, variant, params_for(variant), timeout_s=60.0))
    loop.begin_countdown(tid)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", default="PSFM", choices=[v.value for v in Variant])
    ap.add_argument("--ticks", type=int, default=500, help="ticks per phase (50 per second)")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--lidar-rays", type=int, default=4000, help="rays per emulated scan (CPU of the lidar pipeline)")
    ap.add_argument("--perception", choices=("process", "thread"), default="process",
                    help="where perception runs (robot.toml [perception] process; default: its own process)")
    ap.add_argument("--switch-interval", type=float, default=None, metavar="S",
                    help="sys.setswitchinterval for this process (GIL hand-over; Python's default 0.005)")
    args = ap.parse_args()
    variant = Variant(args.variant)
    if args.switch_interval is not None:
        sys.setswitchinterval(args.switch_interval)

    port = free_port()
    emu = subprocess.Popen([sys.executable, "-m", "app.cli", "emulate", "--seed", str(args.seed),
                            "--listen", f"tcp/127.0.0.1:{port}", "--lidar-rays", str(args.lidar_rays)], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        emu.stdout.readline()
        cfg = load_config().with_zenoh(mode="client", connect=(f"tcp/127.0.0.1:{port}",), listen=())
        cfg = replace(cfg, perception=PerceptionSettings(process=args.perception == "process"))
        link = open_link(cfg, goal=(30.0, 0.0))
        sess = session(port)
        watch = OdomWatch(sess)
        events: list = []
        loop = ControlLoop(link, [], on_event=lambda kind, tid, data: events.append(kind))
        time.sleep(0.5)

        # 1. event-driven ticks
        trial(loop, link, variant, 1)
        event_lat, transport, in_link, ticks = [], [], [], 0
        prev = link.stats()["last_odom_arrival"]
        while ticks < args.ticks + 150:  # the countdown (150 ticks) first
            if not watch.new.wait(1.0):
                raise RuntimeError("odometry stopped")
            watch.new.clear()
            sample = watch.samples[-1]
            deadline = time.monotonic() + 0.005  # the link's own subscriber may get it a moment later
            while link.stats()["last_odom_arrival"] == prev and time.monotonic() < deadline:
                time.sleep(0)
            prev = link.stats()["last_odom_arrival"]
            loop.tick()
            ticks += 1
            if ticks > 150:
                st = link.stats()
                event_lat.append(st["last_publish_t"] - sample)
                transport.append(st["last_odom_arrival"] - sample)
                in_link.append(st["latency"])
        robot_rt = control(sess, "state")["cmd_latency"][-args.ticks:]
        loop.cancel(1, "bench phase over")
        control(sess, "reset")

        # 2. the periodic loop, as the server runs it
        loop.start()
        trial(loop, link, variant, 2)
        time.sleep(3.2)  # countdown
        ages = []
        t_end = time.monotonic() + args.ticks / 50.0
        last = None
        while time.monotonic() < t_end:
            time.sleep(0.002)
            st = link.stats()
            if st["last_publish_t"] != last and watch.samples:
                last = st["last_publish_t"]
                older = [s for s in watch.samples[-5:] if s <= last]
                if older:
                    ages.append(last - older[-1])
        snap = loop.stats.snapshot()
        robot_periodic = control(sess, "state")["cmd_latency"][-args.ticks:]
        emu_loop = control(sess, "state")["loop"]
        loop.stop()
        link.close()
        sess.close()
    finally:
        emu.terminate()
        emu.wait(timeout=30)

    print(f"\nzenoh loopback latency: robot = `pedsafe emulate` (own process, router), link = ZenohLink + "
          f"perception + ControlLoop, variant {variant.value}, {args.ticks} ticks per phase, "
          f"{args.lidar_rays} lidar rays, perception in a {args.perception}, GIL switch interval {sys.getswitchinterval() * 1e3:g} ms\n")
    rows = [
        ("event-driven: odom sample -> cmd_vel publish", event_lat, "p99 < 5"),
        ("  of which: sample -> arrival at the link", transport, ""),
        ("  of which: arrival -> cmd_vel publish (link + loop)", in_link, ""),
        ("event-driven: odom publish -> cmd_vel at robot", robot_rt, ""),
        ("periodic 50 Hz: newest odom sample age at publish", ages, "<= 20 + p99 above"),
        ("periodic 50 Hz: odom publish -> cmd_vel at robot", robot_periodic, ""),
    ]
    print(f"{'measure':52s} {'p50 ms':>8s} {'p99 ms':>8s} {'max ms':>8s}  target")
    for name, a, target in rows:
        a = np.asarray(a, dtype=float)
        print(f"{name:52s} {pct(a, 50):8.3f} {pct(a, 99):8.3f} {pct(a, 100):8.3f}  {target}")
    print(f"{'periodic 50 Hz: loop period':52s} {snap['period_p50_ms']:8.3f} {snap['period_p99_ms']:8.3f}"
          f" {'':8s}  nominal {snap['nominal_period_ms']:g}")
    print(f"{'periodic 50 Hz: jitter |period - 20 ms|':52s} {'':8s} {snap['jitter_p99_ms']:8.3f}")
    print(f"{'periodic 50 Hz: compute per tick':52s} {snap['compute_p50_ms']:8.3f} {snap['compute_p99_ms']:8.3f}"
          f" {'':8s}  overruns {snap['overruns']} of {snap['ticks']}")
    if emu_loop:
        print(f"{'emulator: odom sample -> on the wire (world step)':52s} {emu_loop['odom_out_p50_ms']:8.3f}"
              f" {emu_loop['odom_out_p99_ms']:8.3f}")
        print(f"{'emulator: tick period':52s} {emu_loop['period_p50_ms']:8.3f} {emu_loop['period_p99_ms']:8.3f}"
              f" {emu_loop['period_max_ms']:8.3f}  (CPU per tick p50 {emu_loop['cpu_p50_ms']:.2f} ms)")
    ok = pct(event_lat, 99) < 5.0
    print(f"\nsensor-to-command p99 {'meets' if ok else 'MISSES'} the 5 ms target on this machine "
          f"(load average {', '.join(f'{x:.1f}' for x in os.getloadavg())})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
