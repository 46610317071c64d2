"""``pedsafe check``: preflight of the real robot link, without driving the robot.

Opens the link as ``pedsafe serve --link zenoh`` does (``app.web.server.make_link``, same
``--robot-config`` / ``--zenoh-config``), runs the serve loop's pacing (a tick per odometry
sample, ``app.control.thread``) with ``observe()`` then ``command(0, 0)`` - zero only, never
motion - and reports, per input, the zenoh key it subscribed to, what arrived, its rate
against the expected one, malformed payloads, whether perception took the frames; then the
link's health, battery, tracks, walls and the sensor-to-command latency.

A warm-up (until every input has shown up, at most ``WARMUP`` s: the perception process
starts meanwhile) precedes the ``--seconds`` window the rates are measured over, from
``ZenohLink.stats()`` counters. Exit 0: ready for a trial; 1: a problem (one line each);
2: bad arguments or config; 130: interrupted (the link is closed cleanly in every case).
"""

from __future__ import annotations

import json
import signal
import threading
import time
from dataclasses import asdict, dataclass, field

from app.commands.common import add_robot_options, one_line, positive_up_to, robot_link_config, zenoh_flags
from app.common.finite import json_safe
from robot_link.base import SimulatedFlag

RATE_HZ = 50.0  # the serve loop's rate: the latency figures are those of serve's loop
WARMUP = 5.0  # [s] at most, waiting for every input before the measured window
SLACK = (0.7, 1.5)  # a rate below lo x 0.7 or above hi x 1.5 of its expected band is a problem
# Expected rates [Hz]: scout_base publishes odom and scout_status together at 50 Hz (the
# emulator sends status at 10 Hz); ZED body tracking 10-15 Hz; the Mid-360 sweeps at 10 Hz.
EXPECTED = {"odom": (50.0, 50.0), "scout_status": (10.0, 50.0), "camera": (10.0, 15.0), "lidar": (10.0, 10.0)}


@dataclass
class InputReport:
    """One subscribed input. ``received``: decoded (for cameras and lidar: taken by
    perception) over the whole check; ``rate_hz`` over the measured window (None: not
    measured); ``accepted``: perception took frames (None for odom and scout_status)."""

    name: str
    key: str
    received: int = 0
    rate_hz: float | None = None
    expected_hz: tuple[float, float] = (0.0, 0.0)
    rejected: int = 0
    last_error: str | None = None
    accepted: bool | None = None


@dataclass
class CheckReport:
    ok: bool = False
    connected: bool = False
    zenoh: str = ""
    robot_config: str = ""
    seconds: float = 0.0  # the measured window [s]
    warmup: float = 0.0  # [s] before it
    interrupted: bool = False
    inputs: list[InputReport] = field(default_factory=list)
    health: dict | None = None
    battery_voltage: float | None = None
    pedestrians: int | None = None
    walls: int | None = None
    latency: dict = field(default_factory=dict)
    realtime: dict = field(default_factory=dict)  # ZenohLink.stats()["realtime"]
    commands_published: int = 0
    dropped: int = 0  # camera and lidar frames perception fell behind on, in the measured window
    dropped_warmup: int = 0  # the same before it, while the perception process started
    emulated: bool = False  # pedsafe emulate at the other end (its liveliness token): trials stored as simulated
    problems: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)  # worth fixing, but the robot may run


def add_parser(sub) -> None:
    p = sub.add_parser("check", help="preflight the real robot link: inputs, rates, health "
                                     "(sends only zero commands)")
    add_robot_options(p)
    p.add_argument("--seconds", type=positive_up_to(600, "seconds"), default=3.0,
                   help="measure rates over this long, after a warm-up of at most 5 s (default 3)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.set_defaults(run=run)


def inputs(cfg) -> list[tuple[str, str, tuple[float, float], str]]:
    """``(name, key, expected Hz, hint)`` per input, name as in ``ZenohLink.stats()``, key as
    the link subscribes (``robot_link.config.input_keys``)."""
    from robot_link.config import input_keys

    key = input_keys(cfg, subscribe=True)
    rows = [("odom", key["odom"], EXPECTED["odom"],
             "is zenoh-bridge-ros2dds running and does robot.toml [topics] odom match?"),
            ("scout_status", key["scout_status"], EXPECTED["scout_status"],
             "is scout_base running and does robot.toml [topics] scout_status match?")]
    for c in cfg.cameras:
        rows.append((c.name, key[c.name], EXPECTED["camera"],
                     f"is its ZED node running with body tracking, and do robot.toml [[cameras]] "
                     f"name = {c.name!r} and [topics] camera_suffix match?"))
    rows.append(("lidar", key["lidar"], EXPECTED["lidar"],
                 "is the Livox driver running and does robot.toml [topics] lidar match?"))
    return rows


def _where(cfg) -> str:
    """The session's mode and endpoints as zenoh will use them (robot.toml's or the file's)."""
    from robot_link.zenoh.session import zenoh_config

    conf = zenoh_config(cfg)
    mode = json.loads(conf.get_json("mode")) or "peer"
    connect = json.loads(conf.get_json("connect/endpoints")) or []
    if isinstance(connect, dict):  # per-mode endpoints
        connect = connect.get(mode, [])
    source = f"config {cfg.zenoh.config_file}" if cfg.zenoh.config_file else "robot.toml [zenoh]"
    return f"zenoh {mode}, connect {', '.join(connect) or '-'} ({source})"


def _band(lo: float, hi: float) -> str:
    return f"~{lo:g}" if lo == hi else f"{lo:g}-{hi:g}"


def _open(args):
    """The link exactly as serve opens it (its goal, from a scenario, is not used: zero only)."""
    from app.web.server import ServerConfig, make_link

    return make_link(ServerConfig(link="zenoh", robot_config=args.robot_config, zenoh_config=args.zenoh_config,
                                  **{f"zenoh_{k}": v for k, v in zenoh_flags(args).items()}), "facing")


def listen(link, seconds: float, stop: threading.Event, report: CheckReport) -> tuple[dict, dict, float]:
    """Tick at the serve loop's pacing for the warm-up and ``seconds``; the stats() at the
    window's start and end and its length [s]."""
    from app.control.thread import LoopThread

    last: dict = {}
    errors: list[str] = []

    def tick() -> None:
        try:
            last["obs"] = link.observe()
            link.command(0.0, 0.0)
        except Exception as exc:  # the loop goes on; the heartbeat sends zero meanwhile
            if not errors:
                errors.append(f"control tick failed: {type(exc).__name__}: {one_line(exc)}")

    loop = LoopThread(tick, 1.0 / RATE_HZ, "pedsafe-check", trigger=link.wait_for_odometry,
                      on_start=link.promote_thread)
    names = [n for n, *_ in inputs(link.config)]
    start = time.monotonic()
    loop.start()
    try:
        while not stop.wait(0.05) and time.monotonic() - start < WARMUP:
            s = link.stats()
            if all(s["received"][n] + s["rejected"][n] > 0 for n in names):
                break
        t0, s0 = time.monotonic(), link.stats()
        report.warmup = t0 - start
        stop.wait(seconds)
        t1, s1 = time.monotonic(), link.stats()
        report.latency = link.latency(since=t0)  # the window's commands, not the warm-up's
        h = link.health()
        report.health = {"ok": h.ok, "link_up": h.link_up, "estop": h.estop, "odom_age": h.odom_age,
                         "perception_age": h.perception_age, "reasons": list(h.reasons)}
        report.battery_voltage = h.battery_voltage
        report.emulated = isinstance(link, SimulatedFlag) and link.simulated
        obs = last.get("obs")
        if obs is not None:
            report.pedestrians, report.walls = int(obs.ped_pos.shape[0]), int(obs.walls.shape[0])
    finally:
        loop.stop()
    report.problems.extend(errors[:1])
    return s0, s1, t1 - t0


def assess(report: CheckReport, rows, s0: dict, s1: dict, window: float) -> None:
    """Fill the inputs and the problems from two stats() snapshots ``window`` [s] apart."""
    heard = report.warmup + window
    missing = set()
    lo_slack, hi_slack = SLACK
    for name, key, (lo, hi), hint in rows:
        got, bad = s1["received"][name], s1["rejected"][name]
        rate = (got - s0["received"][name]) / window if window > 0.5 else None
        sensor = name not in ("odom", "scout_status")
        row = InputReport(name, key, got, rate, (lo, hi), bad, s1["last_error"].get(name),
                          (got > 0) if sensor else None)
        report.inputs.append(row)
        what = "odometry" if name == "odom" else name
        arrived = s1.get("arrived", {}).get(name, 0)
        if got == 0 and bad == 0 and arrived > 0:  # on the key, but perception took none
            missing.add(name)
            report.problems.append(
                f"{name}: {arrived} messages on key {key!r} but none taken by perception "
                f"({s1.get('unplaced', {}).get(name, 0)} before any odometry could place them)")
        elif got == 0 and bad == 0:
            missing.add(name)
            report.problems.append(f"no {what} on key {key!r} in {heard:.0f} s: {hint}")
        elif got == 0:
            missing.add(name)
        elif rate is not None and rate < lo * lo_slack:
            report.problems.append(f"{name} at {rate:.1f} Hz, expected {_band(lo, hi)}")
        elif rate is not None and rate > hi * hi_slack:
            report.problems.append(f"{name} at {rate:.1f} Hz, expected {_band(lo, hi)}: "
                                   f"more than one publisher on {key!r}?")
        if bad:
            report.problems.append(f"{name}: {bad} malformed message{'s' * (bad != 1)}"
                                   f"{', none decoded' if got == 0 else ''}: {row.last_error}")
    report.commands_published = s1["published"]
    report.realtime = s1.get("realtime", {})
    if report.realtime.get("refused"):
        report.warnings.append(f"real-time priority refused, the latency tail will be longer: "
                               f"{report.realtime['refused']}")
    report.dropped, report.dropped_warmup = s1["dropped"] - s0["dropped"], s0["dropped"]
    if report.dropped:
        report.warnings.append(f"perception fell behind its inputs: {report.dropped} camera and lidar frames "
                               f"dropped in {window:.1f} s (the oldest go first; tracks and walls lag)")
    redundant = {"no odometry"} if "odom" in missing else set()
    redundant |= {f"no {n}" for n in missing}
    for reason in (report.health or {}).get("reasons", []):
        if reason == "link down":  # first: it explains the rest
            report.problems.insert(0, f"link down: no zenoh session with the robot ({report.zenoh})")
        elif reason not in redundant:
            report.problems.append(f"link not ready: {reason}")
    if report.health is not None and not report.health["ok"] and not report.problems:
        report.problems.append("link not ready (health not ok)")
    if report.interrupted:
        report.problems.append(f"interrupted after {heard:.1f} s")
    report.ok = not report.problems


def check(args, cfg, stop: threading.Event) -> CheckReport:
    report = CheckReport(zenoh=_where(cfg), robot_config=str(args.robot_config or "packaged robot_link/robot.toml"),
                         seconds=args.seconds)
    rows = inputs(cfg)
    try:
        link = _open(args)
    except ConnectionError as exc:
        report.inputs = [InputReport(n, k, expected_hz=e, accepted=None) for n, k, e, _ in rows]
        report.problems.append(f"cannot connect: {one_line(exc)}")
        return report
    except ValueError:
        raise  # a bad config (exit 2)
    except Exception as exc:  # e.g. the perception process would not start
        report.problems.append(f"cannot open the link: {type(exc).__name__}: {one_line(exc)}")
        return report
    report.connected = True
    try:
        link.stop()
        s0, s1, window = listen(link, args.seconds, stop, report)
        report.interrupted = stop.is_set()
        report.seconds = window
    finally:
        link.stop()
        link.close()  # zero command, session closed, perception process ended
    assess(report, rows, s0, s1, window)
    return report


class _Interrupts:
    """SIGINT / SIGTERM end the check early (the link then closes as usual); a second
    SIGINT raises KeyboardInterrupt. Only in the main thread, where signals can be caught."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self._previous: dict = {}

    def _handle(self, signum, frame) -> None:
        if self.event.is_set() and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.event.set()

    def __enter__(self) -> threading.Event:
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}
        return self.event

    def __exit__(self, *exc) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)


def as_json(report: CheckReport) -> str:
    return json.dumps(json_safe(asdict(report)), allow_nan=False)


def render(report: CheckReport) -> str:
    when = (f"{report.seconds:.1f} s measured after {report.warmup:.1f} s warm-up, zero commands only"
            if report.connected else "not connected")
    out = [f"pedsafe check: {report.zenoh}; robot config {report.robot_config}; {when}"]
    head = ("input", "key", "msgs", "rate [Hz]", "expected", "rejected", "perception")
    rows = [head] + [(i.name, i.key, str(i.received), "-" if i.rate_hz is None else f"{i.rate_hz:.1f}",
                      _band(*i.expected_hz), str(i.rejected),
                      "-" if i.accepted is None else ("accepted" if i.accepted else "none"))
                     for i in report.inputs]
    widths = [max(len(r[c]) for r in rows) for c in range(len(head))]
    right = {2, 3, 4, 5}
    for r in rows:
        out.append("  " + "  ".join(v.rjust(w) if c in right else v.ljust(w)
                                    for c, (v, w) in enumerate(zip(r, widths))).rstrip())
    for i in report.inputs:
        if i.last_error:
            out.append(f"  {i.name} last error: {i.last_error}")
    if report.connected:
        h = report.health or {}
        out.append(f"link health: {'ok' if h.get('ok') else 'NOT ok: ' + '; '.join(h.get('reasons', []))}")
        if report.emulated:
            out.append("robot: pedsafe emulate (not the real robot: its trials are stored as simulated)")
        v = report.battery_voltage
        out.append(f"battery: {'-' if v is None else f'{v:.1f} V'}")
        out.append(f"perception: {report.pedestrians if report.pedestrians is not None else '-'} pedestrians "
                   f"tracked, {report.walls if report.walls is not None else '-'} walls mapped, "
                   f"frames dropped (perception behind) {report.dropped} in the window, "
                   f"{report.dropped_warmup} while it started")
        lat = report.latency
        if lat.get("latency_n"):
            out.append(f"latency [ms] over {lat['latency_n']} commands in the window: odometry sample "
                       f"-> cmd_vel p50 {lat['sample_to_cmd_p50_ms']:.2f} p99 {lat['sample_to_cmd_p99_ms']:.2f}; "
                       f"arrival -> cmd_vel p50 {lat['arrival_to_cmd_p50_ms']:.2f} "
                       f"p99 {lat['arrival_to_cmd_p99_ms']:.2f}")
        else:
            out.append("latency: no figures (no command followed an odometry sample)")
        out.append(f"commands: {report.commands_published} published, zero only")
        rt = report.realtime
        if rt.get("priority"):
            threads = rt.get("threads") or []
            out.append(f"real-time: SCHED_FIFO {rt['priority']} on {len(threads)} threads"
                       f"{' (' + ', '.join(threads) + ')' if threads else ''}")
        elif rt:
            out.append("real-time: off (robot.toml [realtime] priority = 0)")
    out.extend(f"warning: {w}" for w in report.warnings)
    out.extend(f"problem: {p}" for p in report.problems)
    out.append("ready for a trial" if report.ok else
               f"NOT ready: {len(report.problems)} problem{'s' * (len(report.problems) != 1)}")
    return "\n".join(out)


def run(args) -> int:
    cfg = robot_link_config(args)  # ValueError (exit 2) before anything connects
    with _Interrupts() as stop:
        report = check(args, cfg, stop)
    print(as_json(report) if args.json else render(report), flush=True)
    if report.interrupted:
        return 130
    return 0 if report.ok else 1
