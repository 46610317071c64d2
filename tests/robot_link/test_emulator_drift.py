"""The emulator's drifting wheel odometry: published odom vs the truth in closed form, the
sensors still on the true world, and the ``pedsafe emulate --odom-*`` options end to end.

Expected poses are the closed-form integrals of the biased wheel velocities (a constant
yaw rate traces a circle, a constant speed a straight line), written here, not taken from
the emulator's integrator.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest
import zenoh

from robot_link.emulator.core import BaseParams, EmulatorCore, EmulatorParams
from robot_link.emulator.node import control
from robot_link.emulator.sensors import OdomDrift, wheel_odometry
from robot_link.ros import msgs, msgs_sensors
from tests.robot_link.linktest_support import free_port
from tests.robot_link.test_emulator import DT, EXACT_ZED, ROOT, odoms, rot, run_core

INSTANT = BaseParams(accel=1e6, alpha=1e6)  # the commanded speed from the first tick on


def core_with(drift: OdomDrift, seed: int = 1, **kw) -> EmulatorCore:
    return EmulatorCore(seed=seed, params=EmulatorParams(base=INSTANT, odom=drift, **kw))


def rel(od, start):
    """Odometry poses (T, 3) relative to the start pose, in the start's axes."""
    p = np.array([[o.x, o.y] for o in od]) - start[:2]
    th = np.array([o.theta for o in od]) - start[2]
    return np.column_stack([p @ rot(start[2]), np.angle(np.exp(1j * th))])


def start_pose(core):
    r = core.world.robot
    return np.array([r.x, r.y, r.theta])


def truth_rel(core, start):
    tr = core.truth()
    p = np.column_stack([tr["x"], tr["y"]]) - start[:2]
    return np.column_stack([p @ rot(start[2]), np.angle(np.exp(1j * (np.array(tr["theta"]) - start[2])))])


def test_exact_by_default_odom_is_the_truth_bit_for_bit():
    core = EmulatorCore(seed=2)
    frames = run_core(core, [(1.5, 0.8)] * 60 + [(0.7, -1.2)] * 60 + [None] * 40)
    od = odoms(frames)
    tr = core.truth()
    got = np.array([[o.x, o.y, o.theta, o.v, o.omega] for o in od])
    want = np.column_stack([tr["x"], tr["y"], tr["theta"], tr["v"], tr["omega"]])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)  # θ goes through a quaternion
    assert (tr["odom_x"], tr["odom_y"], tr["odom_theta"]) == (tr["x"], tr["y"], tr["theta"])


def test_heading_bias_turns_a_straight_drive_into_an_arc():
    b, v, n = math.radians(2.0), 1.2, 500  # 10 s
    core = core_with(OdomDrift(heading_bias=b))
    start = start_pose(core)
    od = rel(odoms(run_core(core, [(v, 0.0)] * n)), start)
    t = np.arange(1, n + 1) * DT
    # Truth: a straight line along the start heading.
    np.testing.assert_allclose(truth_rel(core, start), np.column_stack([v * t, 0 * t, 0 * t]), atol=1e-9)
    # Odom: heading error b·T exactly, the path the circle of radius v/b.
    np.testing.assert_allclose(od[:, 2], b * t, atol=1e-9)
    np.testing.assert_allclose(od[:, 0], v / b * np.sin(b * t), atol=1e-9)
    np.testing.assert_allclose(od[:, 1], v / b * (1 - np.cos(b * t)), atol=1e-9)
    assert od[-1, 2] == pytest.approx(math.radians(20.0))  # 2 deg/s over 10 s


def test_scale_error_stretches_the_distance_by_s_v_t():
    s, v, n = 0.03, 1.5, 600
    core = core_with(OdomDrift(scale=s))
    start = start_pose(core)
    frames = run_core(core, [(v, 0.0)] * n)
    od = rel(odoms(frames), start)
    t = np.arange(1, n + 1) * DT
    err = od[:, :2] - truth_rel(core, start)[:, :2]
    np.testing.assert_allclose(err[:, 0], s * v * t, atol=1e-9)  # 0.54 m after 12 s
    np.testing.assert_allclose(err[:, 1], 0.0, atol=1e-9)
    np.testing.assert_allclose(od[:, 2], 0.0, atol=1e-12)
    # The twist reports the wheel speed, as does scout_status.
    assert all(o.v == pytest.approx((1 + s) * v) for o in odoms(frames))
    st = [msgs.decode_scout_status(m["scout_status"][0]) for _, m in frames if "scout_status" in m]
    assert st[-1].linear_velocity == pytest.approx((1 + s) * v)


def test_yaw_scale_and_bias_on_a_circle():
    k, b, s, v, w, n = 0.05, math.radians(1.5), -0.02, 0.8, 0.6, 400
    core = core_with(OdomDrift(heading_bias=b, yaw_scale=k, scale=s))
    start = start_pose(core)
    od = rel(odoms(run_core(core, [(v, w)] * n)), start)
    t = np.arange(1, n + 1) * DT
    tr = truth_rel(core, start)
    np.testing.assert_allclose(np.angle(np.exp(1j * tr[:, 2])), np.angle(np.exp(1j * w * t)), atol=1e-9)
    w_o, v_o = (1 + k) * w + b, (1 + s) * v
    np.testing.assert_allclose(np.angle(np.exp(1j * (od[:, 2] - tr[:, 2]))),
                               np.angle(np.exp(1j * (w_o - w) * t)), atol=1e-9)
    np.testing.assert_allclose(od[:, 0], v_o / w_o * np.sin(w_o * t), atol=1e-9)
    np.testing.assert_allclose(od[:, 1], v_o / w_o * (1 - np.cos(w_o * t)), atol=1e-9)


def test_no_drift_at_rest():
    core = core_with(OdomDrift(heading_bias=math.radians(3.0), scale=0.05))
    frames = run_core(core, [(1.0, 0.0)] * 50 + [(0.0, 0.0)] * 100)
    od = odoms(frames)
    assert od[60].theta == od[-1].theta and od[60].x == od[-1].x  # the wheels stand: nothing counts
    assert od[-1].theta == pytest.approx(start_pose(core)[2] + math.radians(3.0) * 50 * DT)
    assert wheel_odometry(0.0, 0.0, OdomDrift(heading_bias=1.0)) == (0.0, 0.0)


def test_the_sensors_see_the_true_world_not_the_odometry():
    b = math.radians(3.0)
    core = core_with(OdomDrift(heading_bias=b, scale=0.05), seed=4, zed=EXACT_ZED)
    frames = run_core(core, [(1.5, 0.0)] * 300)  # 6 s: 18° and 0.45 m of drift
    tr = core.truth()
    truth = {round(c, 6): (x, y, th) for c, x, y, th in zip(tr["clock"], tr["x"], tr["y"], tr["theta"])}
    ped = {round(c, 6): np.array(p[0]) for c, p in zip(tr["clock"], tr["ped_pos"])}
    assert np.abs(core.scenario.walls[..., 1]).tolist() == [[1.6, 1.6], [1.6, 1.6]]
    odom = {round(t, 6): (o.x, o.y, o.theta) for t, o in zip(tr["clock"], odoms(frames))}
    lidar_checked = cams_checked = 0
    for _, m in frames[-60:]:
        for payload in m.get(core.keys["lidar"], []):
            cloud = msgs_sensors.decode_pointcloud(payload)
            x, y, th = truth[round(cloud.stamp - core.epoch_offset, 6)]
            lid = core.config.lidar
            world = (cloud.points[:, :2] @ rot(lid.yaw).T + (lid.x, lid.y)) @ rot(th).T + (x, y)
            z = cloud.points[:, 2] + lid.z
            # Wall returns (mid-height, off the floor and ceiling) lie on the true walls y = ±1.6.
            band = (z > 1.0) & (z < 2.5) & (np.abs(world[:, 1]) > 1.2)
            assert band.sum() > 50
            assert np.abs(np.abs(world[band, 1]) - 1.6).max() < 0.1
            # ... and placed with the drifted odom pose they would not.
            xo, yo, tho = odom[round(cloud.stamp - core.epoch_offset, 6)]
            w_odom = (cloud.points[band, :2] @ rot(lid.yaw).T + (lid.x, lid.y)) @ rot(tho).T + (xo, yo)
            assert np.abs(np.abs(w_odom[:, 1]) - 1.6).max() > 0.3
            lidar_checked += 1
        for cam in core.config.cameras:
            for payload in m.get(core.keys[cam.name], []):
                o = msgs_sensors.decode_objects(payload)
                sample = round(o.stamp - core.epoch_offset, 6)
                if not len(o) or sample not in ped:
                    continue
                x, y, th = truth[sample]
                world = (o.position[:, :2] @ rot(cam.yaw).T + (cam.x, cam.y)) @ rot(th).T + (x, y)
                assert np.linalg.norm(world - ped[sample], axis=1).min() < 1e-6
                cams_checked += 1
    assert lidar_checked >= 10 and cams_checked >= 5
    od = odoms(frames)[-1]
    assert abs(od.theta - tr["theta"][-1]) == pytest.approx(b * 300 * DT, abs=1e-9)  # odom did drift


@pytest.mark.parametrize("field, value", [("heading_bias", math.nan), ("yaw_scale", -1.0),
                                          ("scale", -2.0), ("scale", math.inf), ("heading_bias", True)])
def test_bad_drift_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        OdomDrift(**{field: value})


def test_cli_emulate_rejects_bad_drift_options(capsys):
    from app.cli import main

    for args, field in ((["--odom-scale", "-1"], "--odom-scale"), (["--odom-yaw-scale", "x"], "--odom-yaw-scale"),
                        (["--odom-heading-bias", "inf"], "--odom-heading-bias")):
        assert main(["emulate", *args]) == 2, args
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and field in err, err


def test_cli_emulate_publishes_the_drift_it_was_given():
    """A real ``pedsafe emulate --odom-yaw-scale 0.5 --odom-scale 1`` turning from rest: the
    odom heading is 1.5x the true one and the odom path twice as long (no bias: both are
    exact factors whatever the speed profile)."""
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "emulate", "--listen", f"tcp/127.0.0.1:{port}",
                             "--lidar-rays", "200", "--odom-yaw-scale", "0.5", "--odom-scale", "1"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    session = None
    try:
        line = proc.stdout.readline()
        assert "odometry drifting" in line and "yaw scale +0.5" in line, line
        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        session = zenoh.open(conf)
        pub = session.declare_publisher("cmd_vel")
        start = control(session, "state")["robot"]
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and control(session, "state")["robot"][2] - start[2] < 0.8:
            pub.put(msgs.encode_twist(0.5, 1.0))
            time.sleep(0.02)
        pub.put(msgs.encode_twist(0.0, 0.0))
        deadline = time.monotonic() + 10.0  # the base brakes to rest (slower if this machine is busy)
        while time.monotonic() < deadline and control(session, "state")["robot"][3:5] != [0.0, 0.0]:
            time.sleep(0.05)
        st = control(session, "state")
        robot, odom = np.array(st["robot"][:3]), np.array(st["odom"])
        assert st["robot"][3] == 0.0 and robot[2] - start[2] > 0.8
        assert odom[2] - start[2] == pytest.approx(1.5 * (robot[2] - start[2]), abs=1e-9)
        tr = control(session, "truth")
        path = lambda x, y: np.hypot(np.diff(x), np.diff(y)).sum()  # noqa: E731
        assert path(tr["odom_x"], tr["odom_y"]) == pytest.approx(2 * path(tr["x"], tr["y"]), rel=1e-3)
    finally:
        if session is not None:
            session.close()
        proc.terminate()
        proc.communicate(timeout=20)
        if proc.poll() is None:
            proc.kill()


def test_emulator_params_default_is_exact():
    assert EmulatorParams().odom == OdomDrift()
    assert dataclasses.replace(EmulatorParams(), odom=OdomDrift(scale=0.1)).odom.scale == 0.1
