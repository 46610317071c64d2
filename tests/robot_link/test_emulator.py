"""The emulated robot: base dynamics, sensor payloads against ground truth, zenoh node, CLI.

Core tests drive ``EmulatorCore`` with real CDR payloads on a hand-made clock; node tests
run the ``Emulator`` on a real zenoh session on loopback (free port, multicast off); the
CLI test runs ``pedsafe emulate`` as a process. Expected values come from closed forms and
transforms written here, not from the emulator's own helpers.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from robot_link.config import CameraExtrinsics, LidarExtrinsics, load_config
from robot_link.emulator import core as emulator
from robot_link.emulator.core import CONTROL_PREFIX, BaseParams, EmulatorCore, base_step
from robot_link.emulator.node import ALIVE_KEY, Emulator, control
from robot_link.emulator.sensors import (
    SURFACE_CEILING,
    SURFACE_FLOOR,
    SURFACE_PERSON,
    SURFACE_WALL,
    LidarParams,
    ZedCamera,
    ZedParams,
    lidar_scan,
)
from robot_link.realtime import policy
from robot_link.ros import msgs, msgs_sensors
from robot_link.sim_link import SimLink
from tests.robot_link.linktest_support import free_port

ROOT = Path(__file__).resolve().parents[2]
DT = 0.02
EXACT_ZED = ZedParams(p_detect=1.0, edge_miss=0.0, far_miss=0.0, std_range0=0.0, std_range_per_m=0.0,
                      std_lateral0=0.0, std_lateral_per_m=0.0, std_z=0.0, std_velocity=0.0, confidence_std=0.0,
                      occlusion=False)  # every person in view is reported (occlusion: test_sim_sensing)


def rot(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def run_core(core: EmulatorCore, commands, t0: float = 100.0):
    """Per entry of ``commands`` ((v, ω) to send, or None): send it at ``now``, then tick
    at ``now + DT``; returns [(tick time, {key: [payload, ...]})]."""
    out = []
    now = t0
    for cmd in commands:
        if cmd is not None:
            core.command(msgs.encode_twist(*cmd), now)
        now = round(now + DT, 9)
        msgs_now: dict[str, list[bytes]] = {}
        for key, payload in core.tick(now):
            msgs_now.setdefault(key, []).append(payload)
        out.append((now, msgs_now))
    return out


def odoms(frames):
    return [msgs.decode_odometry(m["odom"][0]) for _, m in frames]


# ---------------------------------------------------------------- the base

def test_base_step_is_clamped_and_rate_limited():
    b = BaseParams()
    assert (b.v_max, b.omega_max, b.accel, b.alpha, b.command_timeout) == (3.0, 2.52, 2.0, 6.0, 0.5)
    v, w = 0.0, 0.0
    for k in range(1, 200):
        v, w = base_step(v, w, 10.0, -10.0, DT)
        assert v == pytest.approx(min(2.0 * DT * k, 3.0))
        assert w == pytest.approx(max(-6.0 * DT * k, -2.52))
    assert base_step(3.0, 0.0, math.inf, 0.0, DT)[0] == 3.0


def test_cmd_vel_stream_integrates_with_limits_and_exact_pose():
    core = EmulatorCore(seed=2)
    start = core.world.robot
    frames = run_core(core, [(5.0, 4.0)] * 150)  # beyond both limits
    od = odoms(frames)
    t = np.arange(1, 151) * DT
    v = np.array([o.v for o in od])
    w = np.array([o.omega for o in od])
    np.testing.assert_allclose(v, np.minimum(2.0 * t, 3.0), atol=1e-9)
    np.testing.assert_allclose(w, np.minimum(6.0 * t, 2.52), atol=1e-9)
    # Heading integrates the realized ω exactly (piecewise constant per tick).
    theta = start.theta + np.cumsum(w) * DT
    np.testing.assert_allclose([o.theta for o in od], np.angle(np.exp(1j * theta)), atol=1e-9)
    # Position: quadrature of v·(cos θ, sin θ) with θ linear within each tick (scipy-free closed form
    # would be step_pose itself; integrate numerically instead, 200 nodes per tick).
    s = np.linspace(0.0, 1.0, 201)
    th0 = np.concatenate([[start.theta], theta[:-1]])
    heading = th0[:, None] + np.outer(w * DT, s)
    dx = v * DT * np.trapezoid(np.cos(heading), s, axis=1)
    dy = v * DT * np.trapezoid(np.sin(heading), s, axis=1)
    np.testing.assert_allclose([o.x for o in od], start.x + np.cumsum(dx), atol=1e-6)
    np.testing.assert_allclose([o.y for o in od], start.y + np.cumsum(dy), atol=1e-6)
    assert od[0].frame_id == "odom" and od[0].child_frame_id == "base_link"


def test_commands_time_out_after_500_ms_then_the_base_brakes():
    core = EmulatorCore(seed=0)
    sent = 50  # 1 s of 1.0 m/s at 50 Hz, then silence
    frames = run_core(core, [(1.0, 0.5)] * sent + [None] * 80)
    v = np.array([o.v for o in odoms(frames)])
    w = np.array([o.omega for o in odoms(frames)])
    last_cmd = 100.0 + (sent - 1) * DT  # arrival time of the last command
    t = np.array([f[0] for f in frames])
    held = t - last_cmd <= 0.5 + 1e-9
    assert np.allclose(v[(t > 100.6) & held], 1.0) and np.allclose(w[(t > 100.6) & held], 0.5)
    # After the timeout the target is zero: ramps down at 2 m/s² and 6 rad/s².
    k = np.flatnonzero(~held)
    after = t[k] - t[k[0] - 1]
    np.testing.assert_allclose(v[k], np.maximum(1.0 - 2.0 * after, 0.0), atol=1e-9)
    np.testing.assert_allclose(w[k], np.maximum(0.5 - 6.0 * after, 0.0), atol=1e-9)
    assert v[-1] == 0.0 and w[-1] == 0.0


def test_the_odometry_goes_out_before_the_world_moves():
    """``step`` gives the base's new odometry without moving the world (the node puts it on
    the wire first); ``advance`` then moves the world onto exactly that pose, once."""
    core = EmulatorCore(seed=0)
    run_core(core, [(1.0, 0.5)] * 10)
    world = core.world
    now = 100.0 + 11 * DT
    out = dict(core.step(now))
    assert core.world is world
    odom = msgs.decode_odometry(out[core.keys["odom"]])
    core.advance()
    r = core.world.robot
    assert (odom.x, odom.y, odom.theta, odom.v, odom.omega) == pytest.approx(
        (r.x, r.y, r.theta, r.v, r.omega), abs=1e-6)
    assert math.hypot(r.x - world.robot.x, r.y - world.robot.y) > 0.005  # it did move (v ≈ 0.44 m/s)
    moved = core.world
    core.advance()  # no step since: the world stays
    assert core.world is moved
    core.step(now + DT)
    core.reset()  # between a step and its advance: the robot stays at rest at the start
    start = core.world
    core.advance()
    assert core.world is start and core.world.robot.v == 0.0
    # A first command arriving between a step and its advance moves the base from the next
    # step on, and the pedestrians start with it, not a tick before (as in SimLink).
    now += 2 * DT
    core.step(now)
    core.command(msgs.encode_twist(0.5, 0.0), now)
    core.advance()
    assert not core.world.peds_active
    core.step(now + DT)
    core.advance()
    assert core.world.peds_active and core.world.robot.v > 0.0


def test_malformed_cmd_vel_is_counted_and_ignored():
    core = EmulatorCore(seed=0)
    good = msgs.encode_twist(0.8, 0.0)
    nan = msgs.encode_any(msgs.TWIST, linear=msgs.T("geometry_msgs/msg/Vector3")(x=math.nan, y=0.0, z=0.0),
                          angular=msgs.T("geometry_msgs/msg/Vector3")(x=0.0, y=0.0, z=0.0))
    rng = np.random.default_rng(5)
    bad = [rng.bytes(48), good[:20], b"", nan, b"\x00\x01\x00\x00" + rng.bytes(7)]
    assert core.command(good, 100.0)
    for payload in bad:
        assert not core.command(payload, 100.01)
    assert core.counters["cmd_vel_rejected"] == len(bad) and core.counters["cmd_vel"] == 1
    assert "Twist" in core.last_error
    v = [o.v for o in odoms(run_core(core, [None] * 30, t0=100.0))]
    assert max(v) == pytest.approx(0.8)  # the good command, untouched by the bad ones
    assert all(math.isfinite(x) for x in v) and core.world.peds_active


def test_estop_button_stops_the_base_and_shows_in_scout_status():
    core = EmulatorCore(seed=0)
    run_core(core, [(1.0, 0.0)] * 60)
    core.set_estop(True)
    frames = run_core(core, [(1.0, 0.0)] * 40, t0=101.2)
    status = [msgs.decode_scout_status(p) for _, m in frames for p in m.get("scout_status", [])]
    assert status and all(s.estop for s in status)
    assert all(20.0 < s.battery_voltage < 30.0 for s in status)
    assert odoms(frames)[-1].v == 0.0


# ---------------------------------------------------------------- same pedestrian as SimLink

def test_pedestrian_and_robot_match_simlink_of_the_same_seed():
    seed = 11
    core = EmulatorCore(seed=seed)
    sim = SimLink("facing", seed=seed, autostart=False)
    try:
        rng = np.random.default_rng(0)
        cmds = [(0.0, 0.0)] * 5 + [(float(a), float(b)) for a, b in
                                   zip(np.clip(np.cumsum(rng.normal(0, 0.1, 500)), 0, 2.5),
                                       rng.normal(0, 0.3, 500))]
        emu_ped, sim_ped, emu_robot, sim_robot = [], [], [], []
        now = 0.0
        for v, w in cmds:
            core.command(msgs.encode_twist(v, w), now)
            if not sim.world.peds_active and (v != 0.0 or w != 0.0):
                sim.set_pedestrians_active(True)  # what the control loop does at the trial's first tick
            sim.command(v, w)
            now = round(now + DT, 9)
            core.tick(now)
            sim.step()
            assert core.world.peds_active == sim.world.peds_active
            assert core.world.t == pytest.approx(sim.world.t) or not sim.world.peds_active
            emu_ped.append(core.world.ped_pos.copy())
            sim_ped.append(sim.world.ped_pos.copy())
            emu_robot.append(core.world.robot.position)
            sim_robot.append(sim.world.robot.position)
        np.testing.assert_allclose(emu_robot, sim_robot, atol=1e-12)
        np.testing.assert_allclose(emu_ped, sim_ped, atol=1e-12)
        assert np.ptp(np.array(emu_ped)[:, 0, 0]) > 5.0  # the pedestrian did walk
    finally:
        sim.close()


def test_pedestrians_start_on_first_motion_or_on_query():
    core = EmulatorCore(seed=0)
    run_core(core, [(0.0, 0.0)] * 20)
    assert not core.world.peds_active
    p0 = core.world.ped_pos.copy()
    run_core(core, [(0.3, 0.0)] + [None] * 30, t0=100.4)
    assert core.world.peds_active and core.world.t == pytest.approx(31 * DT)
    assert np.hypot(*(core.world.ped_pos - p0)[0]) > 0.05
    core.reset(seed=0)
    assert not core.world.peds_active and core.world.robot.v == 0.0
    np.testing.assert_array_equal(core.world.ped_pos, p0)

    q = EmulatorCore(seed=0, start_on="query")
    run_core(q, [(0.5, 0.0)] * 10)
    assert not q.world.peds_active
    q.start_pedestrians()
    run_core(q, [None], t0=100.2)
    assert q.world.peds_active
    with pytest.raises(ValueError, match="start_on"):
        EmulatorCore(start_on="never")


def test_a_reset_keeps_the_frames_the_sensors_took_and_their_rhythm():
    """Frames sampled before a reset (in flight, or states not yet rendered) still go out,
    and no sensor misses a frame period, even when the scenario changes its crowd size."""
    core = EmulatorCore(seed=1)
    period, n = core.params.camera_every * DT, core.scenario.n_peds
    sensors = [core.keys[c.name] for c in core.config.cameras] + [core.keys["lidar"]]
    sent: dict[str, list[tuple[float, float]]] = collections.defaultdict(list)  # key -> (publish, sample)

    def collect(out, now):
        for key, payload in out:
            if key in sensors:
                decode = msgs_sensors.decode_pointcloud if key == core.keys["lidar"] else msgs_sensors.decode_objects
                sent[key].append((now, decode(payload).stamp - core.epoch_offset))

    now = 100.0
    for _ in range(22):
        now = round(now + DT, 9)
        collect(core.tick(now), now)
    for i in range(2):  # two states the sensors have not rendered when the reset comes (k = 22,
        # a camera's tick, and 23),
        now = round(now + DT, 9)
        collect(core.step(now), now)
        if i == 0:
            core.advance()  # the second one's world step still pending (the node is publishing)
    reset_at = now
    core.reset(scenario="crowd", seed=2)
    assert core.scenario.n_peds > n
    for _ in range(30):
        now = round(now + DT, 9)
        collect(core.tick(now), now)
    for key in sensors:  # every frame period sampled once, across the reset
        np.testing.assert_allclose(np.diff([s for _, s in sent[key]]), period, atol=1e-6, err_msg=key)
    old_after = [(t, s) for key in sensors for t, s in sent[key] if s <= reset_at < t]
    assert any(s > reset_at - 2 * DT for _, s in old_after)  # the unrendered states were rendered
    assert len({round(s, 6) for _, s in old_after}) >= 2


def test_resets_in_a_row_before_the_sensors_run_render_each_world_with_its_own_crowd():
    core = EmulatorCore(seed=1, params=dataclasses.replace(emulator.EmulatorParams(), zed=EXACT_ZED))
    now = 100.0
    for _ in range(22):  # up to a camera's tick (k = 22) whose state waits for the sensors
        now = round(now + DT, 9)
        core.tick(now)
    now = round(now + DT, 9)
    core.step(now)
    core.advance()
    core.reset(scenario="crowd", seed=2)
    with pytest.raises(ValueError):
        core.reset(scenario="nowhere")  # refused, and nothing changed
    assert core.scenario_name == "crowd" and core.world.ped_pos.shape == (core.scenario.n_peds, 2)
    for _ in range(3):
        now = round(now + DT, 9)
        core.step(now)
        core.advance()
    core.reset(scenario="facing", seed=3)
    frames = []
    for _ in range(15):
        now = round(now + DT, 9)
        frames += [msgs_sensors.decode_objects(p) for key, p in core.tick(now)
                   if key in {core.keys[c.name] for c in core.config.cameras}]
    # Frames of the old facing world (1 pedestrian), the crowd's (several) and the new facing
    # world's, each rendered by cameras reset for its own crowd (a mismatch raises).
    seen = [len(f) for f in frames]
    assert len(frames) >= 5 and 1 < max(seen) <= 6


# ---------------------------------------------------------------- ZED objects

def ring_of_people(n=360, radii=(1.0, 4.0, 9.0, 14.0)):
    a = np.linspace(-math.pi, math.pi, n, endpoint=False)
    return np.concatenate([np.column_stack([r * np.cos(a), r * np.sin(a)]) for r in radii])


def test_camera_frame_positions_transform_back_to_the_world_and_respect_the_fov():
    cfg = load_config()
    pose = (2.0, -1.0, 0.7)
    people = ring_of_people() @ rot(0.3).T + pose[:2]
    vel = np.tile([0.5, -0.2], (len(people), 1))
    seen_by = []
    for cam_cfg in cfg.cameras:
        cam = ZedCamera(cam_cfg, len(people), EXACT_ZED)
        frame = cam.frame(5.0, people, vel, pose, np.random.default_rng(0))
        objs = msgs_sensors.decode_objects(msgs_sensors.encode_objects(frame))
        assert objs.frame_id == f"{cam_cfg.name}_left_camera_frame"
        assert np.all(objs.tracking_ok) and np.all(objs.is_person)
        # Independent inverse transform: camera -> base_link -> odom.
        p_r = objs.position[:, :2] @ rot(cam_cfg.yaw).T + (cam_cfg.x, cam_cfg.y)
        world = p_r @ rot(pose[2]).T + pose[:2]
        d = np.linalg.norm(world[:, None] - people[None], axis=2)
        match = d.argmin(axis=1)
        assert d.min(axis=1).max() < 1e-5  # float32 on the wire
        np.testing.assert_allclose(objs.position[:, 2], EXACT_ZED.centroid_height - cam_cfg.z, atol=1e-6)
        # Velocity over ground in camera axes.
        v_world = objs.velocity[:, :2] @ rot(pose[2] + cam_cfg.yaw).T
        np.testing.assert_allclose(v_world, vel[match], atol=1e-6)
        # Exactly the people inside the 114° FOV and the range window are reported.
        rel = (people - pose[:2]) @ rot(pose[2])
        rel_c = (rel - (cam_cfg.x, cam_cfg.y)) @ rot(cam_cfg.yaw)
        bearing = np.degrees(np.arctan2(rel_c[:, 1], rel_c[:, 0]))
        rng_h = np.hypot(*rel_c.T)
        inside = (np.abs(bearing) <= 57.0) & (rng_h >= EXACT_ZED.min_range) & (rng_h <= EXACT_ZED.max_range)
        assert sorted(match.tolist()) == np.flatnonzero(inside).tolist()
        seen_by.append(set(match.tolist()))
        assert len(set(objs.label_id.tolist())) == len(objs)
        assert all(lb == f"Body_{i}" for lb, i in zip(objs.label, objs.label_id))
    both = seen_by[0] & seen_by[1]
    # Overlap duplicates: in front of the robot, between the two frusta (|bearing| < 24° from far away).
    rel = (people - pose[:2]) @ rot(pose[2])
    bearing_robot = np.degrees(np.arctan2(rel[:, 1], rel[:, 0]))
    far = np.hypot(*rel.T) > 3.0
    assert {i for i in range(len(people)) if far[i] and abs(bearing_robot[i]) < 22.0} <= both
    assert all(abs(bearing_robot[i]) < 26.0 for i in both if far[i])
    assert len(both) > 20


def test_camera_noise_confidence_and_lifecycle():
    cam_cfg = CameraExtrinsics("zed_left", 0.2, 0.06, 0.8, 0.0)
    p = ZedParams()
    cam = ZedCamera(cam_cfg, 1, p)
    rng = np.random.default_rng(3)
    pose = (0.0, 0.0, 0.0)
    err, rngs, conf = [], [], []
    for k in range(600):
        r = 2.0 + 10.0 * (k % 60) / 60
        person = np.array([[0.2 + r, 0.06]])  # straight ahead of the camera
        o = cam.frame(k * 0.1, person, np.zeros((1, 2)), pose, rng)
        if len(o) and o.tracking_state[0] == msgs_sensors.TRACKING_OK:
            err.append(o.position[0, 0] - r)
            rngs.append(r)
            conf.append(o.confidence[0])
    err, rngs, conf = np.array(err), np.array(rngs), np.array(conf)
    z = err / (p.std_range0 + p.std_range_per_m * rngs)  # along the line of sight here
    assert abs(z.mean()) < 0.15 and 0.85 < z.std() < 1.15
    assert np.all((conf >= 1) & (conf <= 99)) and np.corrcoef(rngs, conf)[0, 1] < -0.8
    assert 0.85 < len(err) / 600 < 1.0  # some frames missed (beyond far_range)

    # Lifecycle: walk out of the FOV -> TERMINATE once -> gone; back in -> a new id.
    cam = ZedCamera(cam_cfg, 1, EXACT_ZED)
    path = [(3.0, 0.0)] * 3 + [(3.0, 10.0)] * 3 + [(3.0, 0.0)] * 2
    states, ids = [], []
    for k, xy in enumerate(path):
        o = cam.frame(k * 0.1, np.array([xy]), np.zeros((1, 2)), pose, rng)
        states.append(o.tracking_state.tolist())
        ids.append(o.label_id.tolist())
    assert states == [[1], [1], [1], [3], [], [], [1], [1]]
    assert ids[0] == ids[2] == ids[3] and ids[6] == ids[7] and ids[6][0] > ids[0][0]

    # A miss in view: SEARCHING with the same id, then OK again.
    flaky = ZedCamera(cam_cfg, 1, dataclasses.replace(EXACT_ZED, p_detect=0.5))
    seq = [flaky.frame(k * 0.1, np.array([[4.0, 0.0]]), np.zeros((1, 2)), pose, rng) for k in range(40)]
    st = [o.tracking_state[0] for o in seq if len(o)]
    assert msgs_sensors.TRACKING_SEARCHING in st and msgs_sensors.TRACKING_OK in st
    assert len({int(o.label_id[0]) for o in seq if len(o)}) < 10  # ids survive short misses


def test_object_ids_wrap_within_int16_as_the_wire_needs():
    cam = ZedCamera(CameraExtrinsics("zed_left", 0.2, 0.06, 0.8, 0.0), 1, EXACT_ZED)
    pose = (0.0, 0.0, 0.0)
    cam._next_id = 32766  # a long-running emulator: 32766 people were born before
    rng = np.random.default_rng(0)
    ids = []
    for k, xy in enumerate([(3.0, 0.0), (3.0, 10.0)] * 4):  # in view, out: a new id each time
        o = cam.frame(k * 0.1, np.array([xy]), np.zeros((1, 2)), pose, rng)
        if len(o) and o.tracking_state[0] == msgs_sensors.TRACKING_OK:
            ids.append(int(o.label_id[0]))
            assert msgs_sensors.decode_objects(msgs_sensors.encode_objects(o)).label_id[0] == ids[-1]
    assert ids == [32766, 32767, 0, 1]


def test_core_camera_payloads_track_the_pedestrian_in_their_own_frames():
    core = EmulatorCore(seed=4)
    frames = run_core(core, [(2.0, 0.0)] * 400)  # meets the pedestrian within the cameras' range
    keys = {c.name: core.keys[c.name] for c in core.config.cameras}
    errors, per_cam = [], {n: 0 for n in keys}
    truth = {round(f[0], 6): (odoms([f])[0]) for f in frames}
    history = {round(c, 6): (x, y) for c, x, y in zip(core.truth()["clock"], core.truth()["x"], core.truth()["y"])}
    ped = {round(c, 6): np.array(p[0]) for c, p in zip(core.truth()["clock"], core.truth()["ped_pos"])}
    for now, m in frames:
        for name, key in keys.items():
            for payload in m.get(key, []):
                o = msgs_sensors.decode_objects(payload)
                per_cam[name] += 1
                sample = round(o.stamp - core.epoch_offset, 6)
                assert now - sample == pytest.approx(core.params.camera_latency, abs=DT)
                if not len(o) or sample not in ped:
                    continue
                od = truth[sample]
                cam = next(c for c in core.config.cameras if c.name == name)
                p_r = o.position[:, :2] @ rot(cam.yaw).T + (cam.x, cam.y)
                world = p_r @ rot(od.theta).T + (od.x, od.y)
                r = np.hypot(*(ped[sample] - history[sample]))
                errors.append(np.linalg.norm(world - ped[sample], axis=1).min() / (0.05 + 0.02 * r))
    assert all(n >= 75 for n in per_cam.values())  # 10 Hz each over 8 s
    assert len(errors) > 40 and np.percentile(errors, 99) < 3.0


# ---------------------------------------------------------------- lidar

def test_lidar_scan_hits_floor_ceiling_walls_and_the_body():
    walls = np.array([[[-5.0, -1.6], [35.0, -1.6]], [[-5.0, 1.6], [35.0, 1.6]]])
    mount = LidarExtrinsics(x=0.1, y=0.0, z=0.45, yaw=0.2)
    pose = (3.0, 0.3, -0.4)
    person = np.array([[6.0, -0.5]])
    params = LidarParams(n_rays=6000, range_std=0.0)
    scan = lidar_scan(np.random.default_rng(1), pose, mount, walls, person, params)
    assert len(scan.points) > 0.9 * params.n_rays  # only rays out of the open hall ends miss
    # Independent transform sensor -> odom.
    sensor_xy = np.array(pose[:2]) + rot(pose[2]) @ (mount.x, mount.y)
    xy = scan.points[:, :2] @ rot(pose[2] + mount.yaw).T + sensor_xy
    z_floor = scan.points[:, 2] + mount.z
    s = scan.surface
    np.testing.assert_allclose(z_floor[s == SURFACE_FLOOR], 0.0, atol=1e-9)
    np.testing.assert_allclose(z_floor[s == SURFACE_CEILING], params.ceiling_height, atol=1e-9)
    np.testing.assert_allclose(np.abs(xy[s == SURFACE_WALL, 1]), 1.6, atol=1e-9)
    body = np.hypot(*(xy[s == SURFACE_PERSON] - person[0]).T)
    np.testing.assert_allclose(body, params.body_radius, atol=1e-9)
    assert np.all(z_floor[s == SURFACE_PERSON] <= params.body_height)
    assert (s == SURFACE_PERSON).sum() >= 10 and (s == SURFACE_WALL).sum() > 1000
    el = np.degrees(np.arctan2(scan.points[:, 2], np.hypot(*scan.points[:, :2].T)))
    assert el.min() >= -7.0 - 1e-9 and el.max() <= 52.0 + 1e-9
    # The body shadows the wall behind it: no wall returns through the person.
    ray_dir = np.arctan2(*(person[0] - sensor_xy)[::-1])
    wall_dirs = np.arctan2(*(xy[s == SURFACE_WALL] - sensor_xy).T[::-1])
    close = np.abs(np.angle(np.exp(1j * (wall_dirs - ray_dir)))) < 0.5 * params.body_radius / 3.0
    assert not np.any(close & (np.hypot(*(xy[s == SURFACE_WALL] - sensor_xy).T) > 3.5)
                      & (z_floor[s == SURFACE_WALL] < params.body_height - 0.3))


def test_lidar_payload_has_the_livox_layout():
    core = EmulatorCore(seed=1)
    frames = run_core(core, [(0.5, 0.0)] * 30)
    clouds = [p for _, m in frames for p in m.get(core.keys["lidar"], [])]
    assert 5 <= len(clouds) <= 7  # 10 Hz over 0.6 s
    raw = msgs.decode(clouds[-1], msgs.POINTCLOUD2)
    assert [(f.name, f.offset, f.datatype, f.count) for f in raw.fields] == [
        ("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1), ("intensity", 12, 7, 1),
        ("tag", 16, 2, 1), ("line", 17, 2, 1), ("timestamp", 18, 8, 1)]
    assert raw.point_step == 26 and raw.height == 1 and raw.row_step == 26 * raw.width
    assert raw.header.frame_id == "livox_frame" and not raw.is_bigendian
    assert len(raw.data) == 26 * raw.width and raw.width > 3000
    rec = np.frombuffer(bytes(raw.data), dtype=np.dtype(
        {"names": ["x", "y", "z", "i", "tag", "line", "ts"], "formats": ["<f4"] * 4 + ["u1", "u1", "<f8"],
         "offsets": [0, 4, 8, 12, 16, 17, 18], "itemsize": 26}))
    stamp = msgs.stamp_to_sec(raw.header.stamp)
    assert np.all(np.diff(rec["ts"]) >= 0)
    assert rec["ts"][0] == pytest.approx(stamp * 1e9, abs=1e3) and rec["ts"][-1] - rec["ts"][0] < 0.1e9
    assert set(np.unique(rec["line"]).tolist()) == {0, 1, 2, 3} and np.all(rec["tag"] == 0)
    assert np.all((rec["i"] >= 0) & (rec["i"] <= 255))
    cloud = msgs_sensors.decode_pointcloud(clouds[-1])
    np.testing.assert_allclose(cloud.points, np.column_stack([rec["x"], rec["y"], rec["z"]]), rtol=1e-6)


# ---------------------------------------------------------------- the zenoh node

@pytest.fixture
def node():
    port = free_port()
    emu = Emulator(scenario="facing", seed=3, listen=(f"tcp/127.0.0.1:{port}",))
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    try:
        yield emu, session
    finally:
        session.close()
        emu.close()


def test_node_speaks_the_robot_protocol_over_zenoh(node):
    emu, session = node
    got: dict[str, list] = {}
    session.declare_subscriber("**", lambda s: got.setdefault(str(s.key_expr), []).append(s.payload.to_bytes()))
    pub = session.declare_publisher("cmd_vel")
    time.sleep(0.3)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and control(session, "state")["robot"][0] < 0.5:
        pub.put(msgs.encode_twist(1.0, 0.0))
        time.sleep(0.02)
    pub.put(b"\x00\x01\x00\x00garbage")
    state = control(session, "state")
    assert state["robot"][0] >= 0.5 and state["peds_active"]
    assert state["counters"]["cmd_vel"] > 10
    for key, decode in (("odom", msgs.decode_odometry), ("scout_status", msgs.decode_scout_status),
                        ("livox/lidar", msgs_sensors.decode_pointcloud),
                        ("zed_left/zed_node/body_trk/skeletons", msgs_sensors.decode_objects),
                        ("zed_right/zed_node/body_trk/skeletons", msgs_sensors.decode_objects)):
        assert got.get(key), f"nothing on {key}"
        decode(got[key][-1])
    assert len(got["odom"]) > 2 * len(got["livox/lidar"])  # 50 Hz vs 10 Hz
    time.sleep(0.1)
    assert control(session, "state")["counters"]["cmd_vel_rejected"] == 1
    state = control(session, "state")
    lat, since_sample = state["cmd_latency"], state["cmd_sample_latency"]
    assert lat and all(0.0 <= x < 1.0 for x in lat)
    # A sample is taken before it is published: the whole loop is never shorter.
    assert len(since_sample) == len(lat) and all(s >= p for s, p in zip(since_sample, lat))


def test_node_control_keys(node):
    emu, session = node
    time.sleep(0.3)
    r = control(session, "reset", scenario="crossing", seed=5)
    assert r["scenario"] == "crossing" and r["seed"] == 5 and not r["peds_active"]
    assert control(session, "start")["ok"]
    time.sleep(0.2)
    assert control(session, "state")["peds_active"]
    assert control(session, "estop", on=True)["estop"] is True
    assert control(session, "estop", on=False)["estop"] is False
    with pytest.raises(RuntimeError, match="scenario"):
        control(session, "reset", scenario="nowhere")
    with pytest.raises(RuntimeError, match="on"):
        control(session, "estop", on="yes")
    with pytest.raises(RuntimeError, match="unexpected keyword"):
        control(session, "start", bogus=1)
    truth = control(session, "truth")
    assert len(truth["t"]) >= 5 and np.array(truth["ped_pos"]).shape[1:] == (1, 2)
    # Still alive after the bad requests.
    n = control(session, "state")["counters"]["ticks"]
    time.sleep(0.2)
    assert control(session, "state")["counters"]["ticks"] > n
    assert CONTROL_PREFIX.startswith("pedsafe/")  # outside the ROS key space of the bridge
    alive = [str(r.ok.key_expr) for r in session.liveliness().get(ALIVE_KEY, timeout=2.0) if r.ok is not None]
    assert alive == [ALIVE_KEY]


def test_a_slow_sensor_never_holds_up_the_odometry(node, monkeypatch):
    # The base and its sensors are separate devices: rendering takes its own thread, so a
    # lidar scan that takes 150 ms (1.5 ticks of the 10 Hz lidar) costs scans, not odometry.
    emu, session = node
    scan = emulator.lidar_scan
    monkeypatch.setattr(emulator, "lidar_scan", lambda *a: (time.sleep(0.15), scan(*a))[1])  # from the next scan
    keys: list[str] = []  # appended from zenoh's thread (list.append is atomic)
    session.declare_subscriber("**", lambda s: keys.append(str(s.key_expr)))
    time.sleep(0.5)
    first, t0 = len(keys), time.monotonic()
    time.sleep(1.5)
    counts = collections.Counter(keys[first:])
    n = {name: counts[emu.core.keys[name]] for name in ("odom", "scout_status", "lidar")}
    elapsed = time.monotonic() - t0
    state = control(session, "state")
    # Coupled, a 150 ms scan every 5th tick would leave ~33 odometry samples in 1.5 s (22 Hz).
    assert n["odom"] >= 0.8 * 50 * elapsed and n["scout_status"] >= 0.8 * 10 * elapsed
    assert 2 <= n["lidar"] < 0.8 * 10 * elapsed  # scans go out, fewer than the 10 Hz asked
    assert state["counters"]["unsensed"] > 0  # the renderer fell behind and dropped the oldest steps


def test_a_failing_lidar_drops_its_scans_and_the_cameras_go_on(node, monkeypatch):
    emu, session = node
    monkeypatch.setattr(emulator, "lidar_scan", lambda *a: 1 / 0)
    keys: list[str] = []  # appended from zenoh's thread (list.append is atomic)
    session.declare_subscriber("**", lambda s: keys.append(str(s.key_expr)))
    time.sleep(0.3)
    first = len(keys)
    time.sleep(1.0)
    counts = collections.Counter(keys[first:])
    state = control(session, "state")
    assert counts[emu.core.keys["lidar"]] == 0 and state["counters"]["sense_errors"] >= 5
    assert all(counts[emu.core.keys[c.name]] >= 5 for c in emu.core.config.cameras)  # ~10 Hz each
    assert counts[emu.core.keys["odom"]] >= 40


def test_the_base_runs_at_real_time_priority_and_the_sensors_do_not():
    port = free_port()
    emu = Emulator(scenario="facing", seed=3, listen=(f"tcp/127.0.0.1:{port}",), realtime=7)
    try:
        # Without CAP_SYS_NICE (test_realtime covers that case) nothing is promoted.
        base = ("SCHED_OTHER", 0) if emu.realtime.refused else ("SCHED_FIFO", 7)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and policy(emu._thread.native_id) != base:
            time.sleep(0.01)
        assert policy(emu._thread.native_id) == base
        assert policy(emu._sensors.native_id) == ("SCHED_OTHER", 0)
    finally:
        emu.close()


def test_cli_emulate_shuts_down_cleanly_on_sigterm_and_sigint():
    ports = {signal.SIGTERM: free_port(), signal.SIGINT: free_port()}
    procs = {sig: subprocess.Popen([sys.executable, "-m", "app.cli", "emulate", "--seed", "2", "--listen",
                                    f"tcp/127.0.0.1:{port}", "--lidar-rays", "500"], cwd=ROOT,
                                   stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for sig, port in ports.items()}
    try:
        for sig, proc in procs.items():
            line = proc.stdout.readline()
            assert f"tcp/127.0.0.1:{ports[sig]}" in line and "seed 2" in line, line
            proc.send_signal(sig)
        for sig, proc in procs.items():
            out, _ = proc.communicate(timeout=20)
            assert proc.returncode == 0, (sig, out)
            assert "stopped" in out and "Traceback" not in out
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def test_cli_emulate_rejects_bad_arguments(capsys):
    from app.cli import main

    handler = signal.getsignal(signal.SIGINT)
    for args, field in ((["--seed", "-1"], "--seed"), (["--scenario", "maze"], "--scenario"),
                        (["--lidar-rays", "0"], "--lidar-rays"), (["--zenoh-config", "/nonexistent.json5"],
                                                                  "--zenoh-config"),
                        (["--listen", "nonsense"], "zenoh.listen")):
        assert main(["emulate", *args]) == 2, args
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and field in err, err
    assert signal.getsignal(signal.SIGINT) is handler


def test_keys_follow_the_link_config_namespace_and_rmw_zenoh_format():
    from robot_link.config import key_expr

    for cfg in (load_config().with_ros(namespace="/lab/scout"),
                load_config().with_ros(key_format="rmw_zenoh", domain_id=7)):
        core = EmulatorCore(cfg, seed=0)
        t = cfg.topics
        # What the link subscribes to must match what the emulator publishes, and vice versa.
        subs = {"odom": key_expr(t.odom, msgs.ODOMETRY, cfg.ros, subscribe=True),
                "lidar": key_expr(t.lidar, msgs.POINTCLOUD2, cfg.ros, subscribe=True),
                **{c.name: key_expr(cfg.camera_topic(c), msgs.OBJECTS_STAMPED, cfg.ros, subscribe=True)
                   for c in cfg.cameras}}
        for name, sub in subs.items():
            assert zenoh.KeyExpr(sub).intersects(zenoh.KeyExpr(core.keys[name])), (sub, core.keys[name])
        link_pub = key_expr(t.cmd_vel, msgs.TWIST, cfg.ros)
        assert zenoh.KeyExpr(core.cmd_key).intersects(zenoh.KeyExpr(link_pub))
        if cfg.ros.key_format == "bridge":
            assert core.keys["odom"] == "lab/scout/odom"
        else:
            assert core.keys["odom"] == "7/odom/nav_msgs::msg::dds_::Odometry_/TypeHashNotSupported"
