"""``pedsafe serve``: the trial server (console, survey and results pages, HTTP API)."""

from __future__ import annotations

import argparse
import logging
import os
import socket
import sys
from pathlib import Path

from app.commands.common import (
    add_robot_options,
    add_sim_model_options,
    int_in,
    positive_up_to,
    robot_files,
    robot_link_config,
    zenoh_flags,
)
from robot_link.base import SimulatedFlag


def add_parser(sub) -> None:
    p = sub.add_parser("serve", help="run the trial server (experimenter console, survey, results)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (beyond localhost PEDSAFE_PASSWORD is required)")
    p.add_argument("--port", type=int_in(0, 65535), default=8000)
    p.add_argument("--estop-port", type=int_in(0, 65535), default=None, metavar="PORT",
                   help="the E-STOP's own listener, which nothing else the server does can delay "
                        "(default --port + 1, next free if busy; 0: any free port)")
    p.add_argument("--data", type=Path, default=Path("data"), metavar="DIR",
                   help="study database and trial series (default ./data; DATABASE_URL overrides the DB)")
    p.add_argument("--link", default="sim",
                   help="robot: sim (embedded simulator), zenoh (real robot), or module:factory")
    add_robot_options(p, when="with --link zenoh: ")
    p.add_argument("--time-scale", type=positive_up_to(1000), default=1.0,
                   help="run the simulated world this many times faster than real time")
    add_sim_model_options(p)
    p.add_argument("--realtime", type=int_in(0, 99), default=None, metavar="PRIO",
                   help="SCHED_FIFO priority of the path from sensors to command (the control loop, the "
                        "E-STOP listener, the simulated world; needs CAP_SYS_NICE): keeps the 50 Hz loop "
                        "steady under web load (default: off with --link sim, robot.toml [realtime] with "
                        "--link zenoh; 0: off)")
    p.add_argument("--view", action=argparse.BooleanOptionalAction, default=True,
                   help="serve the viser 3D view of the forces (default on)")
    p.add_argument("--view-port", type=int_in(0, 65535), default=8080, help="port of the 3D view (next free if busy)")
    p.add_argument("--view-host", default="127.0.0.1",
                   help="address the 3D view binds (it has no login: loopback by default)")
    p.add_argument("--view-blinded", action="store_true",
                   help="while the study is blinded, the 3D view also hides what tells the variants apart "
                        "(force field, force arrows, predictions)")
    p.add_argument("--rerun", action=argparse.BooleanOptionalAction, default=True,
                   help="record every trial as <data>/recordings/<study id>-<trial id>.rrd (default on)")
    p.add_argument("--allowed-host", action="append", default=[], metavar="NAME",
                   help="another DNS name clients reach the server by (repeatable); the loopback "
                        "names, --host, this machine's names and IP addresses always work")
    p.add_argument("--min-free-mb", type=positive_up_to(10**7), default=100.0, metavar="MB",
                   help="refuse to arm a trial with less free space in --data (default 100 MB)")
    p.set_defaults(run=run)


def urls(host: str, port: int) -> dict[str, str]:
    shown = socket.gethostname() if host in ("0.0.0.0", "::") else host
    if ":" in shown and not shown.startswith("["):
        shown = f"[{shown}]"
    base = f"http://{shown}:{port}"
    return {"console": f"{base}/console.html", "survey": f"{base}/survey.html?token=<participant's token>",
            "results": f"{base}/results.html", "docs": f"{base}/docs"}


def run(args) -> int:
    import uvicorn

    from app.control.link_status import link_realtime
    from app.web.auth import PASSWORD_FILE, AuthConfigError, is_loopback, resolve_password
    from app.web.server import ServerConfig, check_link, create_app

    if args.data.exists() and not args.data.is_dir():
        raise ValueError(f"--data: {args.data} exists and is not a directory")
    try:
        password, generated = resolve_password(args.data, args.host)
    except AuthConfigError as exc:
        print(f"pedsafe serve: error: {exc}", file=sys.stderr)
        return 2
    for flag in robot_files(args):
        if args.link != "zenoh":
            raise ValueError(f"{flag}: only applies with --link zenoh")
    for flag, value in (("--sensing", args.sensing), ("--base", args.base)):
        if value != "ideal" and args.link != "sim":
            raise ValueError(f"{flag}: only applies with --link sim")
    if args.link == "zenoh" and args.time_scale != 1.0:
        raise ValueError("--time-scale: a real robot (or the emulator) runs in real time; use 1")
    if args.link == "zenoh":
        robot_link_config(args)  # a bad robot.toml or zenoh config: one line now, not at startup
    # A database that is corrupted, or not this data folder's (app/store/data_dir.py): one line
    # (a ValueError, exit 2) now, rather than a traceback from the server's startup.
    from app.store.repository import Store

    Store.open(args.data).close()
    config = ServerConfig(data_dir=args.data, host=args.host, port=args.port, link=args.link,
                          time_scale=args.time_scale, sensing=args.sensing, base=args.base,
                          password=password, view=args.view,
                          view_port=args.view_port, view_host=args.view_host, view_blinded=args.view_blinded,
                          rerun=args.rerun, min_free_mb=args.min_free_mb, allowed_hosts=tuple(args.allowed_host),
                          realtime=args.realtime,
                          estop_port=(args.estop_port if args.estop_port is not None
                                      else args.port + 1 if 0 < args.port < 65535 else 0),
                          zenoh_config=args.zenoh_config, robot_config=args.robot_config,
                          **{f"zenoh_{k}": v for k, v in zenoh_flags(args).items()})
    check_link(config)
    app = create_app(config)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")

    class Server(uvicorn.Server):
        async def startup(self, sockets=None) -> None:
            await super().startup(sockets)
            if self.started:
                port = args.port
                for srv in getattr(self, "servers", []):
                    for sock in getattr(srv, "sockets", []) or []:
                        port = sock.getsockname()[1]
                        break
                u = urls(args.host, port)
                lab = app.state.lab
                world = "SIMULATED robot" if lab.simulated else "REAL robot"
                if isinstance(lab.link, SimulatedFlag):  # ZenohLink: pedsafe emulate may come or go
                    world += " (as of now: each trial is labelled when it is armed)"
                print(f"pedsafe trial server: {world}, time scale {args.time_scale:g}, data in {args.data}/",
                      flush=True)
                print(f"  console: {u['console']}\n  survey:  {u['survey']} (each participant's link "
                      f"is shown in the console)\n  results: {u['results']}\n  API:     {u['docs']}",
                      flush=True)
                if app.state.view is not None:
                    print(f"  3D view: {app.state.view.url}", flush=True)
                realtime = link_realtime(lab.link)
                if realtime is not None and realtime["priority"] > 0:
                    print(f"  real-time: priority {realtime['priority']}, "
                          + (f"REFUSED ({realtime['refused']})" if realtime["refused"]
                             else f"threads {', '.join(realtime['threads']) or '(starting)'}"), flush=True)
                if app.state.estop_listener is not None:
                    print(f"  E-STOP:  POST /api/estop also on port {app.state.estop_listener.port} "
                          "(its own listener; the console uses both)", flush=True)
                if os.environ.get("PEDSAFE_PASSWORD"):
                    print("  password: from PEDSAFE_PASSWORD", flush=True)
                elif generated:
                    print(f"  password: {password}  (generated now; kept in {args.data / PASSWORD_FILE})",
                          flush=True)
                else:
                    print(f"  password: in {args.data / PASSWORD_FILE}", flush=True)
                if lab.recovered:
                    print(f"  interrupted by the last shutdown (kept, re-queued): trials {lab.recovered}",
                          flush=True)
                if not is_loopback(args.host):
                    print(f"  listening on {args.host}: reachable from the network", flush=True)

    server = Server(uvicorn.Config(app, host=args.host, port=args.port, log_level="warning"))
    server.run()
    return 0 if server.started else 1
