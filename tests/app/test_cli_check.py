"""``pedsafe check`` against a real ``pedsafe emulate`` subprocess on a free loopback port.

The emulator is the zenoh router (zenoh-bridge-ros2dds' place); each check connects to it
as a client through its robot.toml, as a lab would. This test's observer session (a
client of the same router) records every cmd_vel the robot receives and every key the
robot publishes on, so the check's keys and its zero-only commands are judged from the
robot's side, not from the check's own report.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import zenoh

from robot_link.ros import msgs
from tests.app.apptest_support import free_port, wait_for

ROOT = Path(__file__).resolve().parents[2]
INPUTS = ("odom", "scout_status", "zed_left", "zed_right", "lidar")


def robot_toml(path: Path, port: int, extra: str = "") -> Path:
    path.write_text(f'[zenoh]\nmode = "client"\nconnect = ["tcp/127.0.0.1:{port}"]\n{extra}')
    return path


def pedsafe(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


class Robot:
    """``pedsafe emulate`` on ``port`` and an observer of what crosses its router."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.proc = subprocess.Popen([sys.executable, "-m", "app.cli", "emulate", "--listen",
                                      f"tcp/127.0.0.1:{port}"], cwd=ROOT, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)
        self.output: list[str] = []
        self.ready = threading.Event()
        threading.Thread(target=self._pump, daemon=True).start()
        if not self.ready.wait(90):
            self.stop()
            raise AssertionError("emulator did not start:\n" + "".join(self.output))
        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        self.session = zenoh.open(conf)
        self.lock = threading.Lock()
        self.cmds: list[tuple[float, float]] = []
        self.keys: set[str] = set()
        self.session.declare_subscriber("cmd_vel", self._on_cmd)
        self.session.declare_subscriber("**", self._on_any)

    def _pump(self) -> None:
        for line in self.proc.stdout:
            self.output.append(line)
            if "listening" in line:
                self.ready.set()

    def _on_cmd(self, sample) -> None:
        v, omega = msgs.decode_twist(sample.payload.to_bytes())
        with self.lock:
            self.cmds.append((v, omega))

    def _on_any(self, sample) -> None:
        with self.lock:
            self.keys.add(str(sample.key_expr))

    def commands_since(self, n: int) -> list[tuple[float, float]]:
        with self.lock:
            return self.cmds[n:]

    def stop(self) -> None:
        if getattr(self, "session", None) is not None:
            self.session.close()
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


@pytest.fixture(scope="module")
def robot():
    r = Robot(free_port())
    try:
        yield r
    finally:
        r.stop()


def assert_zero_only(cmds: list[tuple[float, float]]) -> None:
    assert cmds, "the robot received no cmd_vel during the check"
    moving = [c for c in cmds if c != (0.0, 0.0)]
    assert not moving, f"{len(moving)} non-zero cmd_vel reached the robot, e.g. {moving[:3]}"


def test_healthy_robot_json_report(robot, tmp_path):
    before = len(robot.commands_since(0))
    proc = pedsafe("check", "--robot-config", str(robot_toml(tmp_path / "robot.toml", robot.port)),
                   "--seconds", "3", "--json")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads(proc.stdout)  # one JSON object, nothing else on stdout
    assert report["ok"] is True and report["problems"] == [] and report["connected"] is True
    rows = {i["name"]: i for i in report["inputs"]}
    assert tuple(rows) == INPUTS
    # Every key the check subscribed to is one the robot publishes on (seen by the observer).
    with robot.lock:
        published = set(robot.keys)
    assert {i["key"] for i in rows.values()} <= published, (rows, published)
    # The emulator sends odom at 50 Hz, status, each camera and the lidar at 10 Hz; the bounds
    # are loose (a busy 2-core machine), yet far from what a missing or doubled stream gives.
    for name, (lo, hi) in {"odom": (30, 70), "scout_status": (5, 15), "zed_left": (5, 16),
                           "zed_right": (5, 16), "lidar": (5, 16)}.items():
        assert lo <= rows[name]["rate_hz"] <= hi, (name, rows[name])
        assert rows[name]["rejected"] == 0 and rows[name]["received"] > 0
    assert all(rows[n]["accepted"] is True for n in ("zed_left", "zed_right", "lidar"))
    assert rows["odom"]["accepted"] is None
    assert report["health"]["ok"] is True and report["health"]["link_up"] is True
    assert 25.0 < report["battery_voltage"] <= 26.4  # the emulator's pack: 26.4 V at reset, draining
    assert report["walls"] >= 1  # the corridor's walls, from real lidar scans through perception
    assert report["latency"]["latency_n"] > 0 and report["latency"]["sample_to_cmd_p50_ms"] > 0
    # The latency is the measured window's: the warm-up's ticks (the perception process
    # starting, ~1.5 s) would add ~75 commands to the window's ~150.
    assert report["latency"]["latency_n"] <= 1.1 * 50 * report["seconds"] + 2, report["latency"]
    assert report["dropped"] >= 0 and report["dropped_warmup"] >= 0
    assert report["emulated"] is True  # pedsafe emulate's liveliness token was seen
    cmds = robot.commands_since(before)
    assert_zero_only(cmds)
    # The check's commands reached the robot (close() adds its final zeros after the count).
    assert len(cmds) >= 0.9 * report["commands_published"] > 0


def test_healthy_robot_table_lists_every_input_and_exits_0(robot, tmp_path):
    before = len(robot.commands_since(0))
    proc = pedsafe("check", "--robot-config", str(robot_toml(tmp_path / "robot.toml", robot.port)),
                   "--seconds", "2")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = proc.stdout
    for name, key in (("odom", "odom"), ("scout_status", "scout_status"),
                      ("zed_left", "zed_left/zed_node/body_trk/skeletons"),
                      ("zed_right", "zed_right/zed_node/body_trk/skeletons"), ("lidar", "livox/lidar")):
        assert any(line.split()[:2] == [name, key] for line in out.splitlines()), (name, out)
    assert "link health: ok" in out and "battery: " in out and "latency [ms] over" in out
    assert "robot: pedsafe emulate (not the real robot" in out
    assert "problem:" not in out and out.rstrip().endswith("ready for a trial")
    # robot.toml's [realtime] priority 40: on, or (without CAP_SYS_NICE) a warning, never a problem.
    rt = [line for line in out.splitlines() if line.startswith(("real-time:", "warning: real-time"))]
    assert rt and (rt[0].startswith("real-time: SCHED_FIFO 40 on ") and "pedsafe-check" in rt[0]
                   or rt[-1].startswith("warning: real-time priority refused")), out
    assert_zero_only(robot.commands_since(before))


def test_wrong_lidar_topic_names_the_lidar_and_its_key(robot, tmp_path):
    before = len(robot.commands_since(0))
    toml = robot_toml(tmp_path / "robot.toml", robot.port, '[topics]\nlidar = "/livox/points"\n')
    proc = pedsafe("check", "--robot-config", str(toml), "--seconds", "1")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    problems = [line for line in proc.stdout.splitlines() if line.startswith("problem:")]
    lidar = [p for p in problems if "lidar" in p]
    assert lidar and "'livox/points'" in lidar[0] and "[topics] lidar" in lidar[0], problems
    assert not any("odom" in p for p in problems), problems  # the rest of the robot is fine
    assert "Traceback" not in proc.stderr
    assert_zero_only(robot.commands_since(before))


def test_malformed_camera_messages_are_counted_and_named(robot, tmp_path):
    """Garbage on one camera's key (from another publisher on the robot's router): the check
    fails naming that camera, how many it rejected (at most what was sent) and why."""
    key = "zed_right/zed_node/body_trk/skeletons"
    sent, halt = [0], threading.Event()

    def inject() -> None:
        while not halt.wait(0.05):
            robot.session.put(key, msgs.CDR_LE_HEADER + bytes(range(40)))
            sent[0] += 1

    injector = threading.Thread(target=inject, daemon=True)
    injector.start()
    try:
        proc = pedsafe("check", "--robot-config", str(robot_toml(tmp_path / "robot.toml", robot.port)),
                       "--seconds", "1")
    finally:
        halt.set()
        injector.join()
    assert proc.returncode == 1, proc.stdout + proc.stderr
    problems = [line for line in proc.stdout.splitlines() if line.startswith("problem:")]
    bad = [re.match(r"problem: zed_right: (\d+) malformed messages?: \S", p) for p in problems]
    counts = [int(m.group(1)) for m in bad if m]
    assert len(counts) == 1 and 1 <= counts[0] <= sent[0], (problems, sent)
    assert not any("zed_left" in p or "lidar" in p for p in problems), problems


def _stats(received: int, dropped: int, published: int) -> dict:
    """A ZenohLink.stats() snapshot with every input at ``received`` messages."""
    zero = dict.fromkeys(INPUTS, 0)
    return {"received": dict.fromkeys(INPUTS, received), "rejected": zero, "arrived": dict.fromkeys(INPUTS, received),
            "unplaced": zero, "last_error": {}, "dropped": dropped, "published": published, "realtime": {}}


def test_frames_dropped_in_the_window_warn_and_the_warm_ups_do_not():
    from app.commands.check import CheckReport, assess, inputs, render
    from robot_link.config import link_config

    rows = inputs(link_config(None))  # the packaged robot.toml
    healthy = {"ok": True, "link_up": True, "estop": False, "odom_age": 0.01, "perception_age": 0.05,
               "reasons": []}

    def report(dropped_before: int, dropped_after: int) -> CheckReport:
        r = CheckReport(connected=True, warmup=1.5, health=dict(healthy))
        # 2 s: odometry at 50 Hz, status, cameras and lidar at 10 Hz, all within their bands
        s1 = _stats(0, dropped_after, 100)
        s1["received"].update(odom=100, scout_status=20, zed_left=20, zed_right=20, lidar=20)
        assess(r, rows, _stats(0, dropped_before, 0), s1, 2.0)
        return r

    quiet = report(30, 30)  # all 30 while perception started
    assert (quiet.dropped, quiet.dropped_warmup) == (0, 30)
    assert quiet.ok and quiet.warnings == [], (quiet.problems, quiet.warnings)
    assert "0 in the window, 30 while it started" in render(quiet)
    behind = report(30, 34)
    assert (behind.dropped, behind.dropped_warmup) == (4, 30)
    assert behind.ok, behind.problems  # a warning: the robot may run, tracks lag
    assert len(behind.warnings) == 1 and "4 camera and lidar frames dropped in 2.0 s" in behind.warnings[0]
    assert "warning: perception fell behind" in render(behind)


def test_no_robot_at_the_port_cannot_connect(tmp_path):
    proc = pedsafe("check", "--robot-config", str(robot_toml(tmp_path / "robot.toml", free_port())),
                   "--seconds", "1")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    problems = [line for line in proc.stdout.splitlines() if line.startswith("problem:")]
    assert problems and "cannot connect" in problems[0], proc.stdout
    assert "Traceback" not in proc.stderr


def test_no_robot_as_peer_says_link_down_and_no_odometry(tmp_path):
    """A peer session opens without anyone to talk to: the check still fails, saying why."""
    conf = tmp_path / "zenoh.json5"
    conf.write_text(json.dumps({"mode": "peer", "connect": {"endpoints": [f"tcp/127.0.0.1:{free_port()}"]},
                                "listen": {"endpoints": []}, "scouting": {"multicast": {"enabled": False}}}))
    proc = pedsafe("check", "--zenoh-config", str(conf), "--seconds", "0.5", "--json")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    report = json.loads(proc.stdout)
    assert report["ok"] is False and report["problems"][0].startswith("link down")
    assert any(p.startswith("no odometry on key 'odom'") for p in report["problems"]), report["problems"]
    assert all(i["received"] == 0 for i in report["inputs"])


def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry.name))
    return out


def test_ctrl_c_closes_the_link_cleanly(robot, tmp_path):
    before = len(robot.commands_since(0))
    toml = robot_toml(tmp_path / "robot.toml", robot.port)
    # Its own session, so the SIGINT goes to the whole group as a terminal's Ctrl-C does.
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "check", "--robot-config", str(toml),
                             "--seconds", "60"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        children = wait_for(lambda: _children(proc.pid), 60, "the perception process")
        wait_for(lambda: len(robot.commands_since(before)) > 10, 60, "the check's commands")
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, out + err
    assert "Traceback" not in err and "problem: interrupted" in out
    gone = [c for c in children if Path(f"/proc/{c}").exists()]
    assert not gone, f"the check left its perception process running: {gone}"
    assert_zero_only(robot.commands_since(before))


@pytest.mark.parametrize("args,needle", [
    (["--seconds", "0"], "--seconds"),
    (["--seconds", "nan"], "--seconds"),
    (["--robot-config", "/nonexistent/robot.toml"], "--robot-config"),
    (["--zenoh-config", "/nonexistent/z.json5"], "--zenoh-config"),
    (["--zenoh-connect", "localhost:7447"], "--zenoh-connect"),
    (["--zenoh-mode", "client", "--zenoh-connect", "tcp/127.0.0.1:7447", "--zenoh-listen", "x"],
     "--zenoh-listen"),
    (["--zenoh-mode", "router"], "--zenoh-mode"),
])
def test_bad_arguments_exit_2_with_one_line(args, needle):
    proc = pedsafe("check", *args)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and not proc.stdout, proc.stderr


@pytest.mark.parametrize("command", [["check"], ["serve", "--link", "zenoh", "--no-view", "--no-rerun"]])
def test_unreadable_config_exits_2_before_connecting(command, tmp_path):
    """check and serve share the robot options: a bad robot.toml or zenoh config is one line."""
    bad_toml = tmp_path / "robot.toml"
    bad_toml.write_text('[topics]\nlidar = "not a topic"\n')
    bad_zenoh = tmp_path / "zenoh.json5"
    bad_zenoh.write_text('{mode: "client", connect: {endpoints: [')
    data = ["--data", str(tmp_path / "data")] if command[0] == "serve" else []
    for flag, path, needle in (("--robot-config", bad_toml, "topics.lidar"),
                               ("--zenoh-config", bad_zenoh, "zenoh.config_file")):
        proc = pedsafe(*command, *data, flag, str(path))
        assert proc.returncode == 2, proc.stdout + proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0] and "Traceback" not in proc.stderr, proc.stderr


def test_session_flags_override_the_robot_toml(robot, tmp_path):
    """--zenoh-connect reaches the robot although robot.toml points at a port with nobody on it."""
    before = len(robot.commands_since(0))
    toml = robot_toml(tmp_path / "robot.toml", free_port())
    proc = pedsafe("check", "--robot-config", str(toml), "--zenoh-connect", f"tcp/127.0.0.1:{robot.port}",
                   "--seconds", "1", "--json")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads(proc.stdout)
    assert report["ok"] and f"tcp/127.0.0.1:{robot.port}" in report["zenoh"]
    assert_zero_only(robot.commands_since(before))


def test_session_flags_only_apply_to_the_zenoh_link(tmp_path):
    proc = pedsafe("serve", "--data", str(tmp_path / "data"), "--no-view", "--no-rerun",
                   "--zenoh-connect", "tcp/127.0.0.1:7447")
    assert proc.returncode == 2 and "--zenoh-connect: only applies with --link zenoh" in proc.stderr, proc.stderr
