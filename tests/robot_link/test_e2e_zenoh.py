"""Two processes over real zenoh on loopback: ``pedsafe emulate`` plays the robot,
``pedsafe serve --link zenoh`` runs the study against it, driven over its HTTP API.

Topology (multicast scouting off, free ports): the emulator is a zenoh router on E (where
zenoh-bridge-ros2dds would be); the server is a peer listening on S and connecting to E
(``--zenoh-config``); this test's observer session connects to both, so it keeps seeing
the server's cmd_vel after the emulator dies, as the base would if only the sensor
computer crashed. The tests share one rig (the study is set to SFM only and the participant
registered when it is made) but not an order: each brings the emulator to the state it
needs (alive, or dead) first, so any one runs alone or in any order. A trial aborted by a
watchdog is a failure, not retried: a false stop is a bug to find.

1. a full trial finishes, with malformed payloads injected on every input topic meanwhile,
   and is stored as simulated (the console sees the emulator's liveliness token); its ground
   truth (the emulator's) matches a SimLink trial of the same seed, variant and goal run
   through the same control loop, within the noise the sensors add;
2. the emulator is SIGKILLed mid-trial: zero cmd_vel follows within the stale-odometry
   bound, the trial is aborted with the reason, and its series is kept;
3. with the robot gone, malformed payloads are counted and rejected, health keeps saying
   why it is not ok (and the robot is no longer taken for the emulator), and the link
   recovers when an emulator comes back; then the base's own E-STOP button latches the
   console's E-STOP until released and cleared.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import os
import queue
import re
import shlex
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import linktest_support
import numpy as np
import pytest
import zenoh
from linktest_support import free_port

from app.control.loop import ControlLoop, TrialPlan
from app.control.ticks import TrialInfo
from app.lab.service import compute_metrics
from app.store.series import SeriesRecorder
from nav_core.metrics import trial_metrics
from nav_core.params import Params, Variant
from nav_core.scenarios import make_scenario
from robot_link.emulator.node import control
from robot_link.ros import msgs, msgs_sensors
from robot_link.sim_link import SimLink
from robot_link.zenoh.link import LATENCY_WINDOW

ROOT = Path(__file__).resolve().parents[2]
PASSWORD = "e2e-zenoh-password"
SEED = 3
PERSON = dict(code="P01", age=30, gender="female", experience="none", trust=4, consent=True)
INPUTS = ("odom", "scout_status", "livox/lidar", "zed_left/zed_node/body_trk/skeletons",
          "zed_right/zed_node/body_trk/skeletons")
SOURCE = {"odom": "odom", "scout_status": "scout_status", "livox/lidar": "lidar",
          "zed_left/zed_node/body_trk/skeletons": "zed_left", "zed_right/zed_node/body_trk/skeletons": "zed_right"}
# Metrics of the emulated trial's ground truth vs the SimLink trial. What the emulated robot
# adds: position noise (2-6 cm at the encounter's ranges), 20-60 ms of sensor latency, two
# unsynchronized 50 Hz loops (a command acts 0-20 ms later than in SimLink's lock-step),
# a limited field of view (the person is lost behind the robot) and what perception makes of
# real scans near a wall (gaps, the odd phantom track the robot swerves around). The head-on
# encounter is sensitive to the command delay: over 12 emulated SFM trials (seeds 2 and 3, at
# several machine loads) the outcomes fell on two branches, one within 0.06 m / 0.10 s of
# SimLink, the other (more delay) with D_lat up to 0.37 m, D_min 0.14 m, T_p 0.28 s smaller.
# The bounds cover both with a margin; duration and path length move with the detours.
# rho_max (the curvature of a noisy path) is not compared.
TIMING = ("stale", "stalled")  # abort reasons of the timing watchdogs (sensor age, loop liveness)
TOL = {"D_min": 0.2, "D_lat": 0.45, "T_p": 0.35, "v_vic": 0.1, "duration": 2.5, "path_length": 3.5}


class Proc:
    """A pedsafe subprocess with its output pumped to a queue."""

    def __init__(self, args: list[str], env: dict | None = None, prefix: list[str] | None = None) -> None:
        self.proc = subprocess.Popen([*(prefix or []), sys.executable, "-m", "app.cli", *args], cwd=ROOT,
                                     env={**os.environ, **(env or {})}, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)
        self.lines: queue.Queue = queue.Queue()
        self.output: list[str] = []
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        for line in self.proc.stdout:
            self.output.append(line)
            self.lines.put(line)
        self.lines.put(None)

    def wait_line(self, pattern: str, timeout: float = 90.0) -> re.Match:
        deadline = time.monotonic() + timeout
        while True:
            try:
                line = self.lines.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError(f"no line matching {pattern!r}:\n" + "".join(self.output)) from None
            if line is None:
                raise AssertionError(f"process exited before {pattern!r}:\n" + "".join(self.output))
            m = re.search(pattern, line)
            if m:
                return m

    def stop(self, sig=signal.SIGTERM, timeout: float = 30.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


def wait_for(pred, timeout: float, what: str, step: float = 0.05):
    """``linktest_support.wait_for`` that fails naming ``what``; polling coarser than its
    default, as most conditions here are HTTP requests."""
    value = linktest_support.wait_for(pred, timeout, step)
    if not value:
        raise AssertionError(f"timed out waiting for {what}")
    return value


@dataclass
class Rig:
    emu: Proc
    srv: Proc
    http: httpx.Client
    h: dict
    observer: zenoh.Session
    emu_port: int
    odom_arrivals: list = field(default_factory=list)  # monotonic arrival times at the observer
    cmds: list = field(default_factory=list)  # (arrival, v, omega)
    participant: dict = field(default_factory=dict)

    def get(self, path):
        r = self.http.get(path, headers=self.h)
        assert r.status_code == 200, r.text
        return r.json()

    def post(self, path, body=None, **kw):
        return self.http.post(path, json=body, headers=kw.pop("headers", self.h))

    def status(self):
        return self.get("/api/status")

    def trial(self, tid):
        return self.get(f"/api/trials/{tid}")


def open_session(endpoints: list[str]) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps(endpoints))
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


# bench/bench_e2e_stress.py runs test 1 under a CPU hog with these: a robot.toml for the server
# (e.g. perception's priority off), command line prefixes for the server and for the emulator (e.g. "chrt -f 30":
# the emulated base and sensors stand for hardware and drivers the hog must not starve, so that
# what is measured is the server's side).
ROBOT_CONFIG = os.environ.get("PEDSAFE_E2E_ROBOT_CONFIG")
EMULATOR_PREFIX = shlex.split(os.environ.get("PEDSAFE_E2E_EMULATOR_PREFIX", ""))
SERVER_PREFIX = shlex.split(os.environ.get("PEDSAFE_E2E_SERVER_PREFIX", ""))


def start_emulator(port: int) -> Proc:
    emu = Proc(["emulate", "--scenario", "facing", "--seed", str(SEED), "--listen", f"tcp/127.0.0.1:{port}"],
               prefix=EMULATOR_PREFIX)
    emu.wait_line(r"pedsafe emulator: .*listening")
    return emu


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("e2e")
    e_port, s_port = free_port(), free_port()
    emu = start_emulator(e_port)
    zconf = tmp / "zenoh-server.json5"
    zconf.write_text(json.dumps({"mode": "peer", "listen": {"endpoints": [f"tcp/127.0.0.1:{s_port}"]},
                                 "connect": {"endpoints": [f"tcp/127.0.0.1:{e_port}"]},
                                 "scouting": {"multicast": {"enabled": False}}}))
    srv = Proc(["serve", "--link", "zenoh", "--zenoh-config", str(zconf), "--data", str(tmp / "data"),
                "--port", "0", "--time-scale", "1", "--no-view", "--no-rerun",  # the link is under test here
                *(["--robot-config", ROBOT_CONFIG] if ROBOT_CONFIG else [])],
               env={"PEDSAFE_PASSWORD": PASSWORD}, prefix=SERVER_PREFIX)
    observer = None
    try:
        base = srv.wait_line(r"console: (http://[\d.]+:\d+)/console.html").group(1)
        assert "robot (as of now: each trial is labelled when it is armed)" in "".join(srv.output)
        http = httpx.Client(base_url=base, timeout=30)
        token = http.post("/api/login", json={"password": PASSWORD}).json()["token"]
        observer = open_session([f"tcp/127.0.0.1:{s_port}", f"tcp/127.0.0.1:{e_port}"])
        rig = Rig(emu, srv, http, {"Authorization": f"Bearer {token}"}, observer, e_port)
        # The emulator's liveliness token: its trials are simulated, not the real robot's.
        wait_for(lambda: rig.status()["simulated"], 10, "the console to see pedsafe emulate")
        observer.declare_subscriber("odom", lambda s: rig.odom_arrivals.append(time.monotonic()))

        def on_cmd(sample) -> None:
            now = time.monotonic()
            rig.cmds.append((now, *msgs.decode_twist(sample.payload.to_bytes())))
        observer.declare_subscriber("cmd_vel", on_cmd)
        # A one-variant study (SFM, the paper's baseline): test 1's tolerances were measured for it.
        r = http.put("/api/study", json={"blinded": False, "variants": ["SFM"], "repeats": 4}, headers=rig.h)
        assert r.status_code == 200, r.text
        r = rig.post("/api/participants", PERSON)
        assert r.status_code == 201, r.text
        rig.participant = r.json()
        yield rig
        http.close()
        emu = rig.emu  # (a test may have started a new one)
    finally:
        if observer is not None:
            observer.close()
        code = srv.stop(signal.SIGTERM)
        emu_code = emu.stop(signal.SIGTERM)
    assert code in (0, -signal.SIGTERM), "".join(srv.output[-30:])  # uvicorn re-raises after a clean shutdown
    assert emu_code in (0, -signal.SIGKILL), "".join(emu.output[-30:])


# ---------------------------------------------------------------- malformed payloads

def malformed(topic: str, rng: np.random.Generator) -> list[bytes]:
    """Random bytes (with and without a CDR header), a truncated valid message and a
    message with a non-finite field (or, for PointCloud2, an inconsistent layout)."""
    if topic == "odom":
        valid = msgs.encode_odometry(msgs.OdomSample(1.0, 1.0, 0.0, 0.0, 0.5, 0.0))
        bad = msgs.encode_odometry(msgs.OdomSample(1.0, math.nan, 0.0, 0.0, 0.5, 0.0))
    elif topic == "scout_status":
        valid = msgs.encode_scout_status(msgs.ScoutStatusSample(1.0, 0, 1, 0, 25.0, 0.0, 0.0))
        bad = msgs.encode_scout_status(msgs.ScoutStatusSample(1.0, 0, 1, 0, math.nan, 0.0, 0.0))
    elif topic == "livox/lidar":
        valid = msgs_sensors.encode_pointcloud(1.0, "livox_frame", rng.normal(size=(50, 3)))
        raw = msgs.decode(valid, msgs.POINTCLOUD2)
        bad = msgs.encode(msgs.T(msgs.POINTCLOUD2)(
            header=raw.header, height=1, width=500, fields=raw.fields, is_bigendian=False,
            point_step=26, row_step=26 * 500, data=raw.data, is_dense=True), msgs.POINTCLOUD2)
    else:
        valid = msgs_sensors.encode_objects(msgs_sensors.make_camera_objects(1.0, "cam", [[2.0, 0.0, 0.1]]))
        bad = msgs_sensors.encode_objects(msgs_sensors.make_camera_objects(1.0, "cam", [[math.nan, 0.0, 0.1]]))
    return [rng.bytes(64), msgs.CDR_LE_HEADER + rng.bytes(90), valid[: len(valid) // 2], bad]


class Injector(threading.Thread):
    """Puts malformed payloads on every input topic, one per topic every ``period`` seconds."""

    def __init__(self, session: zenoh.Session, period: float = 0.25) -> None:
        super().__init__(daemon=True)
        self.session, self.period = session, period
        rng = np.random.default_rng(1)
        self.payloads = {t: malformed(t, rng) for t in INPUTS}
        self.sent = dict.fromkeys(INPUTS, 0)
        self.halt = threading.Event()

    def run(self) -> None:
        k = 0
        while not self.halt.wait(self.period):
            for topic, options in self.payloads.items():
                self.session.put(topic, options[k % len(options)])
                self.sent[topic] += 1
            k += 1

    def stop(self) -> dict:
        self.halt.set()
        self.join()
        return dict(self.sent)


def check_rejected(before: dict, after: dict, sent: dict) -> None:
    """Every payload injected was rejected, except camera/lidar ones the link's bounded queue
    dropped undecoded (counted in ``dropped``); none was taken as data."""
    dropped = after["dropped"] - before["dropped"]
    for topic, n in sent.items():
        src = SOURCE[topic]
        got = after["rejected"][src] - before["rejected"][src]
        if src in ("odom", "scout_status"):  # decoded on arrival, never queued
            assert got == n, (src, got, n, after["last_error"])
        else:
            assert n - dropped <= got <= n, (src, got, n, dropped)
        assert n >= 3


# ---------------------------------------------------------------- the SimLink reference

def simlink_trial(variant: Variant, params: Params, timeout_s: float, goal_radius: float, goal) -> dict:
    """The same trial on the embedded simulator through the same control loop (stepped in
    lock-step, so deterministic), heading for ``goal``: its metrics."""
    link = SimLink("facing", seed=SEED, autostart=False)
    link.reset(dataclasses.replace(link.scenario, robot_goal=goal), SEED)
    rec = SeriesRecorder()
    events = []
    loop = ControlLoop(link, [rec], on_event=lambda kind, tid, data: events.append((kind, data)))
    info = TrialInfo(trial_id=1, participant_code="P01", variant_code="X", variant=variant.value,
                     params={}, simulated=True)
    loop.arm(TrialPlan(1, info, variant, params, timeout_s=timeout_s, goal_radius=goal_radius))
    loop.begin_countdown(1)
    while not any(kind == "ended" for kind, _ in events):
        loop.tick()
        link.step()
    link.close()
    ended = [d for kind, d in events if kind == "ended"][0]
    assert ended["state"] == "finished" and ended["reason"] == "goal", ended
    return compute_metrics(rec.take(1))


def truth_metrics(truth: dict, duration: float) -> dict:
    t = np.asarray(truth["t"])
    keep = t <= duration + 1e-9
    m = trial_metrics(t[keep], np.column_stack([truth["x"], truth["y"]])[keep], np.asarray(truth["theta"])[keep],
                      np.asarray(truth["v"])[keep], np.asarray(truth["ped_pos"])[keep],
                      np.asarray(truth["ped_vel"])[keep], start=np.asarray(truth["start"]),
                      goal=np.asarray(truth["goal"]), walls=np.asarray(truth["walls"]))
    return m.as_dict()


def emulator_alive(rig: Rig) -> None:
    """An emulator on the rig's endpoint, the link healthy and seeing it (a test before may
    have killed it)."""
    if rig.emu.proc.poll() is not None:
        rig.emu = start_emulator(rig.emu_port)
    wait_for(lambda: healthy(rig), 60, "a healthy link to the emulator")
    wait_for(lambda: rig.status()["simulated"], 10, "the console to see pedsafe emulate")


def emulator_dead(rig: Rig) -> None:
    """No robot: the emulator killed (if a test before did not) and the link saying so."""
    if rig.emu.proc.poll() is None:
        rig.emu.stop(signal.SIGKILL)
    wait_for(lambda: not (st := rig.status())["health"]["ok"] and not st["simulated"]
             and "odometry" in " ".join(st["health"]["reasons"]), 30, "the link to see the robot gone")


def healthy(rig: Rig):
    h = rig.status()["health"]
    return h["ok"] and h


def post_when_healthy(rig: Rig, path: str) -> None:
    """POST an arm/start, which the server refuses (409) while a watchdog is tripped; a
    camera frame late by a few ms on a loaded machine is not what these tests are about."""
    def attempt():
        wait_for(lambda: healthy(rig), 60, "a healthy link (odometry, both cameras, lidar)")
        r = rig.post(path)
        assert r.status_code in (200, 409), r.text
        return r.status_code == 200 or ("not healthy" not in r.text and pytest.fail(r.text))
    wait_for(attempt, 30, f"{path} to be accepted")


# ---------------------------------------------------------------- 1. a whole trial

def run_with_garbage(rig: Rig, tid: int) -> tuple[dict, dict, dict]:
    """Start armed trial ``tid`` with malformed payloads on every input until it ends:
    (trial, link_stats before, payloads sent per topic)."""
    before = rig.status()["link_stats"]
    injector = Injector(rig.observer)
    post_when_healthy(rig, f"/api/trials/{tid}/start")
    injector.start()
    try:
        done = wait_for(lambda: (t := rig.trial(tid))["state"] not in ("armed", "running") and t, 120,
                        "the trial to end", step=0.25)
    finally:
        sent = injector.stop()
    return done, before, sent


def test_trial_over_zenoh_matches_a_simlink_trial_of_the_same_seed(rig):
    emulator_alive(rig)
    study = rig.get("/api/study")
    assert study["variants"] == ["SFM"], study["variants"]
    tid = next_trial(rig)
    assert not control(rig.observer, "reset")["peds_active"]  # the robot back at the start
    post_when_healthy(rig, f"/api/trials/{tid}/arm")
    variant = Variant(rig.trial(tid)["variant"])
    done, before, sent = run_with_garbage(rig, tid)
    time.sleep(0.3)
    st = rig.status()
    # No retry: a trial a watchdog aborted (a stale sensor, a stalled loop) is a false stop.
    timing = any(w in (done["reason"] or "") for w in TIMING)
    assert done["state"] == "finished" and done["end_reason"] == "goal", \
        (done["state"], done["reason"], "a timing watchdog's false stop" if timing else "")
    assert done["simulated"] and st["simulated"]  # stored apart from a real robot's trials
    assert st["loop_alive"] and st["health"]["ok"], st["health"]
    check_rejected(before, st["link_stats"], sent)
    # The console's sensor-to-command figures: one per command the trial's ticks computed.
    ls = st["link_stats"]
    assert ls["latency_n"] >= min(LATENCY_WINDOW, 40 * done["metrics"]["duration"])
    assert ls["arrival_to_cmd_p50_ms"] > 0.0
    assert st["link_stats"]["received"]["odom"] - before["received"]["odom"] > 40 * done["metrics"]["duration"]

    truth = control(rig.observer, "truth")
    # The goal stays fixed in odom (robot.toml's default), which on the emulator (odometry
    # reset onto its world) is its world's frame: the scenario's goal, as on SimLink.
    series = np.load(io.BytesIO(rig.http.get(f"/api/trials/{tid}/series.npz", headers=rig.h).content))
    assert series["goal"] == pytest.approx(make_scenario("facing").robot_goal, abs=1e-9)
    reference = simlink_trial(variant, Params.from_mapping(study["params"][variant.value]),
                              study["timeout_s"], study["goal_radius"], series["goal"])
    emulated = truth_metrics(truth, done["metrics"]["duration"])
    print(f"\nvariant {variant.value}, seed {SEED}")
    for key in ("passed", *TOL):
        print(f"  {key:12s} simlink {reference[key]:8.3f}  emulator truth {emulated[key]:8.3f}  "
              f"server (tracked) {done['metrics'][key]:8.3f}")
    assert emulated["passed"] and reference["passed"] and done["metrics"]["passed"]
    for key, tol in TOL.items():
        assert abs(emulated[key] - reference[key]) <= tol, (key, emulated[key], reference[key])
    # The server's own metrics come from the tracked pedestrians (a phantom track can pull T_p and
    # D_min down, so only their timing is compared with the truth here).
    assert abs(done["metrics"]["duration"] - emulated["duration"]) < 0.1
    assert abs(done["metrics"]["path_length"] - emulated["path_length"]) < 0.2


# ---------------------------------------------------------------- 2. the robot dies mid-trial

def next_trial(rig: Rig) -> int:
    """The participant's next scheduled trial, rating the finished ones first (the protocol
    wants a rating before the next trial)."""
    pid = rig.participant["participant"]["id"]
    trials = sorted(rig.get(f"/api/trials?participant_id={pid}"), key=lambda t: t["index"])
    for t in trials:
        if t["state"] == "finished":
            r = rig.post(f"/api/trials/{t['id']}/survey", dict(comfort=4, smoothness=4, distance=4, speed=4),
                         headers={"Authorization": f"Bearer {rig.participant['survey_token']}"})
            assert r.status_code == 201, r.text
    return next(t["id"] for t in trials if t["state"] == "scheduled")


def test_emulator_killed_mid_trial_zero_command_and_abort_with_data_kept(rig):
    emulator_alive(rig)
    tid = next_trial(rig)
    # The experimenter puts the robot back at the start (the emulator's reset key).
    assert not control(rig.observer, "reset")["peds_active"]
    post_when_healthy(rig, f"/api/trials/{tid}/arm")
    post_when_healthy(rig, f"/api/trials/{tid}/start")
    wait_for(lambda: (s := rig.status())["trial"] and s["trial"]["phase"] == "running"
             and s["trial"]["elapsed"] > 2.0, 30, "the trial under way")
    rig.emu.stop(signal.SIGKILL)
    t_kill = time.monotonic()
    assert rig.emu.proc.returncode == -signal.SIGKILL
    aborted = wait_for(lambda: (t := rig.trial(tid))["state"] == "aborted" and t, 30, "the abort")
    assert "link fault" in aborted["reason"] and "odometry" in aborted["reason"], aborted["reason"]
    assert aborted["end_reason"] == "aborted" and aborted["has_series"]
    time.sleep(0.3)

    last_odom = max(t for t in rig.odom_arrivals if t <= t_kill + 1.0)
    after = [(t, v, w) for t, v, w in rig.cmds if t > last_odom]
    moving_before = [v for t, v, _ in rig.cmds if last_odom - 0.5 < t <= last_odom]
    assert moving_before and max(moving_before) > 0.3  # it was driving when the robot died
    zero_at = next(t for t, v, w in after if v == 0.0 and w == 0.0)
    assert all(v == 0.0 and w == 0.0 for t, v, w in after if t >= zero_at), "moved again after stopping"
    delay = zero_at - last_odom
    print(f"\nlast odometry -> zero cmd_vel: {delay * 1e3:.0f} ms "
          f"(odometry stale after 200 ms, then {max(0.0, delay - 0.2) * 1e3:.0f} ms)")
    # The rule (docs/architecture.md, "Safety rules"): odometry older than 200 ms -> zero command; the reaction is due
    # within 200 ms of the odometry going stale.
    assert delay <= 0.4, delay

    series = np.load(io.BytesIO(rig.http.get(f"/api/trials/{tid}/series.npz", headers=rig.h).content))
    assert series["t"].size > 50 and np.all(np.diff(series["t"]) > 0) and series["t"][-1] > 1.9
    assert np.ptp(series["robot_xy"][:, 0]) > 1.0 and np.max(series["v_cmd"]) > 0.3
    replacement = rig.trial(aborted["replaced_by"])
    assert replacement["state"] == "scheduled" and replacement["variant"] == aborted["variant"]


# ---------------------------------------------------------------- 3. garbage with the robot gone

def test_malformed_payloads_without_a_robot_are_rejected_and_the_link_recovers(rig):
    emulator_dead(rig)
    before = rig.status()
    assert not before["health"]["ok"] and before["loop_alive"]
    injector = Injector(rig.observer, period=0.05)
    injector.start()
    time.sleep(1.0)
    sent = injector.stop()
    time.sleep(0.3)
    st = rig.status()
    check_rejected(before["link_stats"], st["link_stats"], sent)
    assert st["loop_alive"] and st["mode"] in ("idle", "stopped")
    assert st["link_stats"]["received"]["odom"] == before["link_stats"]["received"]["odom"]
    reasons = " ".join(st["health"]["reasons"])
    assert not st["health"]["ok"] and "odometry" in reasons and "lidar" in reasons, reasons
    assert st["simulated"] is False  # its liveliness token went with it
    assert all(v == 0.0 and w == 0.0 for t, v, w in rig.cmds[-20:])
    # The robot comes back on the same endpoint: zenoh reconnects, the watchdogs clear.
    rig.emu = start_emulator(rig.emu_port)
    wait_for(lambda: healthy(rig), 30, "the link to recover")
    wait_for(lambda: rig.status()["simulated"], 10, "the console to see the emulator again")
    assert rig.get("/api/health")["ok"]

    # The base's own E-STOP (scout_status vehicle_state 1): latched by the console, zero
    # commands, not clearable while the button is down, clearable once released.
    control(rig.observer, "estop", on=True)
    st = wait_for(lambda: (s := rig.status())["estop"] and s, 10, "the base E-STOP to latch")
    assert st["health"]["estop"] and not st["health"]["ok"]
    n = len(rig.cmds)
    time.sleep(0.3)
    assert len(rig.cmds) > n and all(v == 0.0 and w == 0.0 for _, v, w in rig.cmds[n:])
    assert rig.post("/api/estop/clear").status_code == 409
    control(rig.observer, "estop", on=False)
    time.sleep(0.3)
    r = rig.post("/api/estop/clear")
    assert r.status_code == 200, r.text
    wait_for(lambda: healthy(rig) and not rig.status()["estop"], 10, "the E-STOP to clear")
