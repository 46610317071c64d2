"""``pedsafe emulate``: the robot (Scout Mini, two ZED 2i, Livox Mid-360) emulated on zenoh.

Listens where ``pedsafe serve --link zenoh`` connects (zenoh-bridge-ros2dds' place) and
speaks the real topics and CDR messages; see robot_link/emulator/core.py. Runs until SIGTERM
or SIGINT, then closes its session cleanly (exit 0).

``--odom-heading-bias`` / ``--odom-yaw-scale`` / ``--odom-scale`` make the published
odometry drift as a skid-steer's wheel odometry does (robot_link.emulator.sensors.OdomDrift);
the sensors keep seeing the true world. E.g. ``--odom-heading-bias 2 --odom-scale 0.03``.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import signal
import sys
import threading
from pathlib import Path

from app.commands.common import int_in
from nav_core.scenarios import SCENARIOS


def _finite(lo: float | None = None):
    """An argparse type: a finite number, > ``lo`` when given."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not math.isfinite(value) or (lo is not None and value <= lo):
            raise argparse.ArgumentTypeError(
                f"expected a finite number{'' if lo is None else f' > {lo:g}'}, got {text!r}")
        return value
    return parse


def add_parser(sub) -> None:
    p = sub.add_parser("emulate",
                       help="emulate the robot and its sensors on zenoh (for `serve --link zenoh`)")
    p.add_argument("--scenario", choices=SCENARIOS, default="facing", help="world to emulate (default facing)")
    p.add_argument("--seed", type=int_in(0), default=0,
                   help="scenario jitter, traits and pedestrian noise (as SimLink)")
    p.add_argument("--config", type=Path, metavar="FILE",
                   help="robot.toml (topics, namespace, key format, sensor extrinsics); default: the packaged one")
    p.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help="zenoh endpoint to listen on (repeatable; default tcp/127.0.0.1:7447)")
    p.add_argument("--mode", choices=("router", "peer"), default="router",
                   help="zenoh mode (default router, like zenoh-bridge-ros2dds)")
    p.add_argument("--zenoh-config", type=Path, metavar="FILE",
                   help="zenoh JSON5 config file instead of --mode/--listen")
    p.add_argument("--start-on", choices=("motion", "query", "immediately"), default="motion",
                   help="when the pedestrians start walking: at the first non-zero cmd_vel after a reset "
                        "(default), on a pedsafe/emulator/start query, or at once")
    p.add_argument("--realtime", type=int_in(0, 99), default=0, metavar="PRIORITY",
                   help="SCHED_FIFO priority of the emulated base's tick and zenoh threads (default 0: off)")
    p.add_argument("--lidar-rays", type=int_in(1, 200_000), default=None, metavar="N",
                   help="rays per lidar scan (default 4000)")
    p.add_argument("--odom-heading-bias", type=_finite(), default=0.0, metavar="DEG_PER_S",
                   help="odometry drift: yaw-rate bias while the wheels turn [deg/s] (default 0; a skid-steer: ~1-3)")
    p.add_argument("--odom-yaw-scale", type=_finite(-1.0), default=0.0, metavar="F",
                   help="odometry drift: reported yaw rate = (1 + F) x true (default 0)")
    p.add_argument("--odom-scale", type=_finite(-1.0), default=0.0, metavar="F",
                   help="odometry drift: reported speed = (1 + F) x true, e.g. 0.03 (default 0)")
    p.set_defaults(run=run)


def run(args) -> int:
    from robot_link.config import load_config
    from robot_link.emulator.core import EmulatorParams
    from robot_link.emulator.node import Emulator
    from robot_link.emulator.sensors import OdomDrift

    config = load_config(args.config)
    params = EmulatorParams()
    if args.lidar_rays is not None:
        params = dataclasses.replace(params, lidar=dataclasses.replace(params.lidar, n_rays=args.lidar_rays))
    drift = OdomDrift(heading_bias=math.radians(args.odom_heading_bias), yaw_scale=args.odom_yaw_scale,
                      scale=args.odom_scale)
    params = dataclasses.replace(params, odom=drift)
    if args.zenoh_config is not None and not args.zenoh_config.is_file():
        raise ValueError(f"--zenoh-config: {args.zenoh_config} is not a readable file")
    listen = tuple(args.listen or ("tcp/127.0.0.1:7447",))
    try:
        emu = Emulator(config, scenario=args.scenario, seed=args.seed, listen=listen, mode=args.mode,
                       zenoh_config_file=str(args.zenoh_config) if args.zenoh_config else None,
                       params=params, start_on=args.start_on, realtime=args.realtime)
    except ConnectionError as exc:
        print(f"pedsafe emulate: error: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        where = f"config {args.zenoh_config}" if args.zenoh_config else f"{args.mode} listening on {', '.join(listen)}"
        cams = ", ".join(c.name for c in config.cameras)
        odom = "exact odometry" if drift == OdomDrift() else (
            f"odometry drifting ({args.odom_heading_bias:g} deg/s heading bias, yaw scale {args.odom_yaw_scale:+g}, "
            f"scale {args.odom_scale:+g})")
        print(f"pedsafe emulator: Scout Mini + ZED ({cams}) + Mid-360, scenario {args.scenario} seed {args.seed}, "
              f"pedestrians start on {args.start_on}, {odom}; zenoh {where}", flush=True)
        if emu.realtime.refused:
            print(f"pedsafe emulate: warning: --realtime {args.realtime} refused: {emu.realtime.refused}",
                  file=sys.stderr, flush=True)
        while not stop.wait(0.2):
            pass
    finally:
        emu.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    with contextlib.suppress(OSError):  # whoever started us stopped reading
        print("pedsafe emulator: stopped", flush=True)
    return 0
