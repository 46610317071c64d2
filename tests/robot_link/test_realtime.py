"""Real-time priority of the sensor-to-command path (robot_link.realtime), on this kernel.

Raising a thread to SCHED_FIFO needs CAP_SYS_NICE (CI runs as root); without it the same
tests check the refusal instead, and a root run also checks the refusal in a child process
that ``setpriv`` started without CAP_SYS_NICE.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import pytest

from app.control.loop import ControlLoop
from app.control.thread import LoopThread
from robot_link.config import RealtimeSettings
from robot_link.realtime import RealtimeReport, policy, promote, promote_current, promote_named
from robot_link.ros import msgs
from robot_link.zenoh.link import open_link
from tests.robot_link.linktest_support import free_port, wait_for
from tests.robot_link.test_zenoh_link import DECLARE_WAIT, Robot, link_config


def in_thread(fn):
    """Run ``fn`` on a fresh thread (so pytest's own thread keeps its policy); its result."""
    box = []
    t = threading.Thread(target=lambda: box.append(fn()))
    t.start()
    t.join(10.0)
    return box[0]


PRIVILEGED = in_thread(lambda: promote(1) is None)


def test_a_promoted_thread_is_fifo_and_neither_its_threads_nor_its_processes_inherit_it():
    def body():
        report = RealtimeReport(12)
        reason = promote_current(12, report, "probe")
        mine = policy()
        inner = []
        t = threading.Thread(target=lambda: inner.append(policy()))
        t.start()
        t.join()
        child = subprocess.run([sys.executable, "-c", "import os; print(os.sched_getscheduler(0))"],
                               capture_output=True, text=True, check=True).stdout.strip()
        return reason, report, mine, inner[0], int(child)

    reason, report, mine, inner, child = in_thread(body)
    if PRIVILEGED:
        assert reason is None and report.threads == ["probe"] and report.refused is None
        assert mine == ("SCHED_FIFO", 12)
    else:
        assert reason.startswith("EPERM") and report.refused == reason and report.threads == []
        assert mine == ("SCHED_OTHER", 0)
    # SCHED_RESET_ON_FORK: a recorder thread or the perception process started from a
    # promoted thread stays ordinary.
    assert inner == ("SCHED_OTHER", 0) and child == os.SCHED_OTHER
    assert policy() == ("SCHED_OTHER", 0)  # the test's own thread was never touched


def test_priority_zero_is_off_and_changes_nothing():
    report = RealtimeReport(0)
    assert in_thread(lambda: (promote_current(0, report), policy())) == (None, ("SCHED_OTHER", 0))
    assert promote_named(0, report=report) == 0
    assert report.as_dict() == {"priority": 0, "threads": [], "refused": None}


@pytest.mark.skipif(os.geteuid() != 0 or shutil.which("setpriv") is None,
                    reason="dropping CAP_SYS_NICE needs root and util-linux's setpriv")
def test_without_cap_sys_nice_the_reason_is_given_and_nothing_changes():
    code = "from robot_link.realtime import promote, policy; print(promote(20)); print(policy())"
    out = subprocess.run(["setpriv", "--bounding-set=-sys_nice", "--inh-caps=-sys_nice", sys.executable, "-c", code],
                         capture_output=True, text=True, cwd=Path(__file__).resolve().parents[2],
                         check=True).stdout.splitlines()
    assert out[0].startswith("EPERM: SCHED_FIFO needs CAP_SYS_NICE or an rtprio limit")
    assert out[1] == "('SCHED_OTHER', 0)"


def test_a_bad_priority_is_a_clear_error():
    reason = in_thread(lambda: promote(120))
    assert reason.startswith("EINVAL" if PRIVILEGED else "EPERM"), reason
    assert not PRIVILEGED or "SCHED_FIFO offers 1..99" in reason
    with pytest.raises(ValueError, match=r"realtime\.priority"):
        RealtimeSettings(100)


def test_loop_thread_calls_on_start_on_its_own_thread():
    seen = []
    thread = LoopThread(lambda: time.sleep(0.005), 0.01, "probe-loop",
                        on_start=lambda: seen.append(threading.current_thread().name))
    thread.start()
    time.sleep(0.05)
    thread.stop()
    assert seen == ["probe-loop"]


@pytest.mark.parametrize("priority", [7, 0])
def test_the_link_and_control_loop_run_their_path_at_the_configured_priority(priority):
    port = free_port()
    cfg = replace(link_config(port, process=True), realtime=RealtimeSettings(priority))
    robot = Robot(port, cfg)
    link = open_link(cfg)
    loop = ControlLoop(link)
    try:
        time.sleep(DECLARE_WAIT)
        robot.start_feeding()
        loop.start()
        assert wait_for(lambda: link.health().ok, timeout=10.0), link.health().reasons
        assert wait_for(lambda: loop.stats.snapshot()["ticks"] > 5, timeout=5.0)
        robot.status(msgs.VEHICLE_STATE_NORMAL)
        assert wait_for(lambda: link.stats()["received"]["scout_status"] >= 1)
        rt = link.stats()["realtime"]
        on_path = [policy(t.native_id) for t in (loop._thread._thread, loop.watch._thread, link._heartbeat_thread)]
        pipes = [policy(t.native_id) for t in link._runner._threads]
        off_path = [policy(os.getpid())]
        child = policy(link._runner.process.pid)
        zenoh_threads = [policy(tid) for tid, name in kernel_threads() if name.startswith("rx-")]
    finally:
        loop.stop()
        link.close()
        robot.close()
    assert rt["priority"] == priority
    # The main thread is not on the path; the perception process and the link's pipe threads to
    # it are real-time just below it (robot.toml's 20, clamped to one below the path's 7), so a
    # CPU hog cannot starve them while the path still preempts them.
    assert off_path == [("SCHED_OTHER", 0)]
    if priority and PRIVILEGED:
        assert child == ("SCHED_FIFO", priority - 1) and pipes == [("SCHED_FIFO", priority - 1)] * 2
        assert f"perception process (priority {priority - 1})" in rt["threads"]
        assert rt["refused"] is None
        assert on_path == [("SCHED_FIFO", priority)] * 3
        assert zenoh_threads and all(p == ("SCHED_FIFO", priority) for p in zenoh_threads)
        for name in ("pedsafe-control", "pedsafe-control-watch", "zenoh-link-heartbeat", "odom callback",
                     "scout_status callback"):
            assert name in rt["threads"], (name, rt["threads"])
        # zenoh's runtime is the process's, and its pools renumber threads they replace
        # (rx-0 may be gone after a whole suite of sessions): any receive and send thread.
        for pool in ("rx-", "tx-"):
            assert any(n.startswith(pool) for n in rt["threads"]), (pool, rt["threads"])
    elif priority:
        assert rt["refused"].startswith("EPERM") and on_path == [("SCHED_OTHER", 0)] * 3
        assert child == ("SCHED_OTHER", 0) and pipes == [("SCHED_OTHER", 0)] * 2
    else:
        assert rt["threads"] == [] and rt["refused"] is None and on_path == [("SCHED_OTHER", 0)] * 3
        assert child == ("SCHED_OTHER", 0) and pipes == [("SCHED_OTHER", 0)] * 2


def kernel_threads() -> list[tuple[int, str]]:
    """(tid, kernel name) of this process's threads."""
    out = []
    for task in Path("/proc/self/task").glob("*"):
        try:
            out.append((int(task.name), (task / "comm").read_text().strip()))
        except OSError:  # ended meanwhile
            continue
    return out
