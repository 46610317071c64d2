"""The lab's safety paths end to end: the robot's own E-STOP over a real zenoh link, the
robot's config reaching the control loop, a failing series recorder, a disk that will not
take the series file."""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import replace

import pytest
import zenoh

from app.lab.service import Lab
from app.store.repository import Store
from app.store.series import load_series
from app.study.protocol import ProtocolError
from robot_link.config import key_expr, load_config
from robot_link.ros import msgs
from robot_link.safety import Limits, SafetyConfig
from robot_link.zenoh.link import ZenohLink
from tests.app.apptest_support import ProbedSimLink, free_port, serve, wait_for

# ----------------------------------------------------------------------------- the base's E-STOP

class Base:
    """The robot side of the zenoh link, as far as this needs: odometry and scout_status."""

    def __init__(self, port: int, cfg) -> None:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        conf.insert_json5("connect/endpoints", "[]")
        conf.insert_json5("scouting/multicast/enabled", "false")
        self.session = zenoh.open(conf)
        ros, t = cfg.ros, cfg.topics
        self.odom_pub = self.session.declare_publisher(key_expr(t.odom, msgs.ODOMETRY, ros))
        self.status_pub = self.session.declare_publisher(key_expr(t.scout_status, msgs.SCOUT_STATUS, ros))

    def odom(self) -> None:
        self.odom_pub.put(msgs.encode_odometry(msgs.OdomSample(time.time(), 0.0, 0.0, 0.0, 0.0, 0.0)))

    def status(self, vehicle_state: int) -> None:
        self.status_pub.put(msgs.encode_scout_status(
            msgs.ScoutStatusSample(time.time(), vehicle_state, 1, 0, 24.6, 0.0, 0.0)))

    def close(self) -> None:
        self.session.close()


@pytest.fixture
def zenoh_lab(tmp_path):
    from robot_link.perception import Perception
    from robot_link.perception.cameras import as_extrinsics

    port = free_port()
    cfg = load_config().with_zenoh(mode="peer", connect=(f"tcp/127.0.0.1:{port}",), listen=(),
                                   multicast_scouting=False)
    base = Base(port, cfg)
    link = ZenohLink(cfg, perception=Perception(cameras=tuple(as_extrinsics(c) for c in cfg.cameras)),
                     goal=(8.0, 0.0))
    lab = Lab(Store.open(tmp_path / "data"), link, simulated=False)
    lab.open()
    try:
        wait_for(lambda: link.health().link_up, timeout=10, what="zenoh link up")
        yield lab, link, base
    finally:
        lab.close()
        link.close()
        base.close()


def status_seen(link, base, vehicle_state: int) -> None:
    """Publish scout_status until the link has received one more of it."""
    n = link.stats()["received"]["scout_status"]
    base.status(vehicle_state)
    wait_for(lambda: link.stats()["received"]["scout_status"] > n, timeout=10, what="scout_status")


def test_robot_estop_latches_and_clears_once_the_base_releases_it(zenoh_lab):
    lab, link, base = zenoh_lab
    base.odom()
    status_seen(link, base, msgs.VEHICLE_STATE_ESTOP)
    wait_for(lambda: lab.loop.estop_latched, timeout=10, what="the loop latched the robot's E-STOP")
    with pytest.raises(ProtocolError, match="robot's own E-STOP"):
        lab.clear_estop()  # the button on the base is still pressed
    assert lab.loop.estop_latched and link.health().estop
    status_seen(link, base, msgs.VEHICLE_STATE_NORMAL)  # the operator releases it
    assert link.health().estop  # the link keeps it latched until the console clears it
    assert lab.clear_estop() == {"estop": False}
    assert not link.health().estop and not lab.loop.estop_latched
    n = lab.loop.stats.ticks
    wait_for(lambda: lab.loop.stats.ticks > n + 5, timeout=10, what="more ticks")
    assert not lab.loop.estop_latched  # not re-latched from the link
    assert lab.store.get_meta("estop", True) is False


def test_console_estop_latches_the_zenoh_link_and_its_clear_releases_it(zenoh_lab):
    lab, link, base = zenoh_lab
    lab.estop("console")
    assert link.health().estop and "e-stop (console)" in link.health().reasons
    assert lab.clear_estop() == {"estop": False}
    assert not link.health().estop


def test_the_robot_config_sets_the_loops_limits_and_deadman(zenoh_lab):
    lab, link, _ = zenoh_lab
    assert lab.loop.limits is link.config.limits
    assert lab.loop._deadman.timeout == link.config.safety.deadman_timeout


# ----------------------------------------------------------------------------- config -> loop

class ConfiguredSimLink(ProbedSimLink):
    """SimLink carrying a robot config, as ZenohLink does (``.config`` with limits and safety)."""

    def __init__(self, config, *a, **kw):
        self.config = config
        super().__init__(*a, **kw)


def test_teleop_uses_the_configs_teleop_limits_and_deadman_timeout(tmp_path):
    cfg = replace(load_config(), limits=Limits(teleop_v_max=0.4, teleop_omega_max=0.6),
                  safety=SafetyConfig(deadman_timeout=0.1))
    link = ConfiguredSimLink(cfg, "facing", seed=0, autostart=False)
    lab = Lab(Store.open(tmp_path / "data"), link)
    lab.open(run_loop=False)
    try:
        assert lab.teleop(2.0, -3.0, True) is None
        r = lab.loop.tick()
        assert r.mode == "teleop" and (r.v_cmd, r.omega_cmd) == (0.4, -0.6)
        assert link.commands[-1] == (0.4, -0.6)
        time.sleep(0.12)  # longer than the config's 0.1 s deadman (the default is 0.15 s)
        r = lab.loop.tick()
        assert r.mode == "idle" and r.v_cmd == 0.0
    finally:
        lab.close()
        link.close()


# ----------------------------------------------------------------------------- the series on disk

def test_failing_series_recorder_aborts_the_trial_with_the_reason(tmp_path):
    with serve(tmp_path) as s:
        rec = s.lab.recorder
        real, seen = rec.on_tick, []

        def on_tick(record):
            if record.trial_id is not None:
                seen.append(record)
                if len(seen) > 30:
                    raise OSError("no space left on device")
            real(record)

        rec.on_tick = on_tick
        tid = s.register()["schedule"][0]["trial_id"]
        t = s.run(tid, until=("aborted", "finished"))
        assert t["state"] == "aborted"
        assert t["reason"] == "SeriesRecorder failed: OSError: no space left on device"
        assert t["replaced_by"]  # re-queued
        stored = s.lab.store.trial(tid)
        kept = load_series(s.data_dir / stored.series_path)["t"]  # what was recorded is kept
        assert 5 < kept.size <= 30 and kept[-1] > 0  # (one sample per instant of the threaded sim)
        wait_for(lambda: s.link.robot.v == 0.0, what="the base braked to a halt")


def test_series_write_error_still_finishes_the_trial_and_keeps_the_series(tmp_path):
    with serve(tmp_path) as s:
        series_dir = s.lab.store.series_dir
        shutil.rmtree(series_dir)
        series_dir.write_text("not a folder")  # every write below it fails (even as root)
        p = s.register()
        tids = [x["trial_id"] for x in p["schedule"]]
        t = s.run(tids[0])
        assert t["state"] == "finished" and t["end_reason"] == "goal"
        path = s.lab.store.trial(tids[0]).series_path
        uid = s.lab.store.study_uid
        assert path == f"series-fallback-{uid}-{tids[0]}.npz" and t["has_series"]
        back = load_series(s.data_dir / path)
        assert back["t"].size > 50 and back["meta"]["trial_id"] == tids[0]
        assert t["metrics"]["D_min"] > 0  # the metrics are computed all the same
        assert "series not written to trials" in t["metrics_error"] and "saved to" in t["metrics_error"]
        assert s.get(f"/api/trials/{tids[0]}/series.npz").status_code == 200
        s.rate(tids[0], p["survey_token"])
        # the fallback spot taken too (a folder where the file would go): kept in memory
        (s.data_dir / f"series-fallback-{uid}-{tids[1]}.npz").mkdir()
        t = s.run(tids[1])
        assert t["state"] == "finished" and not t["has_series"]
        assert "kept in memory only" in t["metrics_error"] and t["metrics"]["D_min"] > 0
        assert s.lab.unsaved_series[tids[1]]["t"].size > 50
