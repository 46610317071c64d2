"""``pedsafe serve --realtime PRIO``: the simulated robot's path from world to command (its
world thread, the control loop, the stall watch, the E-STOP listener) at SCHED_FIFO, as
robot.toml ``[realtime]`` puts the real robot's; and the telemetry socket's send grid.

Raising a thread to SCHED_FIFO needs CAP_SYS_NICE (CI runs as root); without it the test
checks the refusal that the console then shows.
"""

from __future__ import annotations

import threading

import httpx
import pytest

from app.control.pacing import Metronome
from app.web.server import ServerConfig, make_link
from robot_link.realtime import policy, promote
from tests.app.apptest_support import PASSWORD, wait_for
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
        threads = {"SimLink": lab.link._thread, "pedsafe-control": lab.loop._thread._thread,
                   "pedsafe-control-watch": lab.loop.watch._thread,
                   "pedsafe-estop-listener": srv.app.state.estop_listener._thread}
        on_path = {name: policy(t.native_id) for name, t in threads.items()}
        uvicorn_main = policy(srv.thread.native_id)  # the web server itself stays ordinary
        report = lab.link.realtime.as_dict()
    ordinary = ("SCHED_OTHER", 0)
    assert uvicorn_main == ordinary
    if priority is None:  # the simulator's default: off
        assert report == {"priority": 0, "threads": [], "refused": None}
        assert set(on_path.values()) == {ordinary}
    elif PRIVILEGED:
        assert report["refused"] is None and sorted(report["threads"]) == sorted(threads), report
        assert on_path == {name: ("SCHED_FIFO", priority) for name in threads}
    else:
        assert report["refused"].startswith("EPERM") and set(on_path.values()) == {ordinary}


def test_realtime_overrides_the_robot_toml_priority_of_the_zenoh_link(tmp_path):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    toml = tmp_path / "robot.toml"
    toml.write_text(f'[zenoh]\nmode = "peer"\nconnect = []\nlisten = ["tcp/127.0.0.1:{port}"]\n'
                    '[realtime]\npriority = 30\n')
    link = make_link(ServerConfig(data_dir=tmp_path, link="zenoh", robot_config=toml, realtime=0), "facing")
    try:
        assert link.config.realtime.priority == 0 and link.realtime.as_dict()["threads"] == []
    finally:
        link.close()


def test_the_metronome_keeps_its_grid_whatever_the_work_between_beats():
    m = Metronome(0.05)
    assert m.wait(10.0) == pytest.approx(0.05)  # the first beat: one period from now
    # 30 ms of work before each wait: still one beat per 50 ms (sleeping a whole period
    # after each message would give 1 / 80 ms).
    now = 10.05
    for _ in range(5):
        now += 0.03
        assert m.wait(now) == pytest.approx(0.02)
        now += 0.02
    assert now == pytest.approx(10.3)
    # A beat more than a period late (a stalled sender) restarts the grid: no burst.
    assert m.wait(now + 0.2) == 0.0
    assert m.wait(now + 0.2) == pytest.approx(0.05)
    with pytest.raises(ValueError, match="period"):
        Metronome(0.0)
