"""``pedsafe serve --realtime PRIO``: the simulated robot's path from world to command (its
world thread, the control loop, the stall watch) at SCHED_FIFO, as robot.toml
``[realtime]`` puts the real robot's, and the E-STOP listener real-time below it.

Raising a thread to SCHED_FIFO needs CAP_SYS_NICE (CI runs as root); without it the test
checks the refusal that the console then shows.
"""

from __future__ import annotations

import threading

import httpx
import pytest

from robot_link.realtime import policy, promote
from tests.app.apptest_support import PASSWORD, wait_for, zenoh_link_from_toml
from tests.app.browser_util import live_server


def _privileged() -> bool:
    box: list[bool] = []
    t = threading.Thread(target=lambda: box.append(promote(1) is None))  # a thread of its own
    t.start()
    t.join(10.0)
    return box[0]


PRIVILEGED = _privileged()


@pytest.mark.parametrize("priority", [6, None])
def test_serve_realtime_puts_the_simulated_world_the_loop_and_the_estop_listener_on_it(tmp_path, priority):
    with live_server(tmp_path / "data", password=PASSWORD, time_scale=1.0, estop_port=0,
                     realtime=priority) as srv:
        lab = srv.app.state.lab
        wait_for(lambda: lab.loop.stats.snapshot()["ticks"] > 5, 60, "the loop to tick")
        # A press on the listener's route, so its thread has certainly started.
        r = httpx.post(f"http://127.0.0.1:{srv.app.state.estop_listener.port}/api/estop", timeout=30)
        assert r.status_code == 200 and r.json()["estop"] is True
        path = {"SimLink": lab.link._thread, "pedsafe-control": lab.loop._thread._thread,
                "pedsafe-control-watch": lab.loop.watch._thread}
        listener = srv.app.state.estop_listener._thread
        if priority and PRIVILEGED:  # each thread promotes itself as it starts: wait for all four
            wait_for(lambda: len(lab.link.realtime.as_dict()["threads"]) == 4, 60, "four threads on the path")
        on_path = {name: policy(t.native_id) for name, t in path.items()}
        listens = policy(listener.native_id)
        uvicorn_main = policy(srv.thread.native_id)  # the web server itself stays ordinary
        report = lab.link.realtime.as_dict()
    ordinary = ("SCHED_OTHER", 0)
    assert uvicorn_main == ordinary
    if priority is None:  # the simulator's default: off
        assert report == {"priority": 0, "threads": [], "refused": None}
        assert set(on_path.values()) == {ordinary} and listens == ordinary
    elif PRIVILEGED:
        assert report["refused"] is None, report
        assert sorted(report["threads"]) == sorted([*path, "pedsafe-estop-listener (priority 1)"]), report
        assert on_path == {name: ("SCHED_FIFO", priority) for name in path}
        # Anyone can send the listener requests: real-time, but below the path (and perception).
        assert listens == ("SCHED_FIFO", 1)
    else:
        assert report["refused"].startswith("EPERM") and set(on_path.values()) == {ordinary}
        assert listens == ordinary


def test_realtime_overrides_the_robot_toml_priority_of_the_zenoh_link(tmp_path):
    with zenoh_link_from_toml(tmp_path, "[realtime]\npriority = 30\n", realtime=0) as (link, _):
        assert link.config.realtime.priority == 0 and link.realtime.as_dict()["threads"] == []
