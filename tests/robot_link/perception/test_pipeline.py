"""Whole pipeline: ZED frames + Mid-360 scans -> world pedestrians and walls (Perception)."""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest

from robot_link.perception import DEFAULT_CAMERAS, Perception, PerceptionParams
from robot_link.perception import api as perception_api


def feed_cameras(perc, synth, rng, t, world, world_vel, pose, bias=None, noise=0.03,
                 phase=(0.0, 0.05)):
    """Both cameras' frames of people at ``world`` (N, 2) for the 10 Hz tick at ``t``;
    camera k samples at t + phase[k] (unsynchronized rigs)."""
    for k, ext in enumerate(DEFAULT_CAMERAS):
        pos, vel, conf, ok, person, _ = synth.zed_frame(
            world(t + phase[k]), world_vel, pose(t + phase[k]), ext.yaw, (ext.x, ext.y), rng,
            noise=noise)
        if bias is not None and len(pos):
            pos[:, :2] += bias[k]  # a slightly miscalibrated camera
        perc.update_cameras(ext.name, pos, vel, conf, ok, person, t + phase[k], pose(t + phase[k]))


def in_robot(p_world, pose, synth):
    x, y, th = pose
    return synth.rot(th).T @ (np.asarray(p_world) - [x, y])


def test_implements_the_link_protocol():
    perc = Perception()
    assert isinstance(perc, perception_api.Perception)
    for name in ("update_cameras", "update_lidar", "pedestrians", "walls"):
        want = list(inspect.signature(getattr(perception_api.Perception, name)).parameters)
        got = list(inspect.signature(getattr(Perception, name)).parameters)
        assert got == want, name


def test_bad_input_is_a_value_error_naming_the_field():
    perc = Perception()
    args = (np.zeros((1, 3)), np.zeros((1, 3)), [80.0], [True], [True])
    with pytest.raises(ValueError, match="cam_name"):
        perc.update_cameras("nope", *args, 0.0, (0, 0, 0))
    with pytest.raises(ValueError, match="positions"):
        perc.update_cameras("zed_left", np.zeros((1, 2)), *args[1:], 0.0, (0, 0, 0))
    with pytest.raises(ValueError, match="stamp"):
        perc.update_cameras("zed_left", *args, float("nan"), (0, 0, 0))
    with pytest.raises(ValueError, match="robot_pose"):
        perc.update_lidar(np.zeros((3, 3)), 0.0, (0, 0))
    with pytest.raises(ValueError, match="label_person"):
        perc.update_cameras("zed_left", *args[:4], [True, False], 0.0, (0, 0, 0))
    with pytest.raises(ValueError, match="cameras"):
        Perception(cameras=(DEFAULT_CAMERAS[0], DEFAULT_CAMERAS[0]))


def test_stamps_before_and_after_data():
    perc = Perception()
    ids, pos, vel, stamp = perc.pedestrians(1.0)
    assert stamp == -math.inf and ids.shape == (0,) and pos.shape == (0, 2)
    segs, wstamp = perc.walls(1.0)
    assert wstamp == -math.inf and segs.shape == (0, 2, 2)
    # An empty frame is still a fresh sample: the stamp moves, nobody appears.
    perc.update_cameras("zed_left", np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0),
                        np.zeros(0, bool), np.zeros(0, bool), 2.5, (0, 0, 0))
    assert perc.pedestrians(2.6)[3] == 2.5


@pytest.mark.parametrize("sync", [0.0, 0.06])
def test_crossing_the_overlap_gives_one_id(synth, sync):
    """A person walks across the robot's view from the left camera's side through the overlap
    to the right camera's side; both cameras report them in the overlap, the cameras are
    miscalibrated by a few cm against each other and not synchronized."""
    rng = np.random.default_rng(11)
    pose0 = (1.0, 2.0, 0.3)
    perc = Perception(params=PerceptionParams(camera_sync=sync))
    r = synth.rot(pose0[2])
    v_rel = np.array([0.0, -1.2])  # robot frame: walking right across at 3 m ahead
    world = lambda t: (r @ (np.array([3.0, 3.6]) + v_rel * t) + pose0[:2])[None]  # noqa: E731
    v_world = (r @ v_rel)[None]
    calls = []
    update = perc.tracker.update
    perc.tracker.update = lambda z, t, std=None: (calls.append(len(z)), update(z, t, std))[1]
    both_seen = 0
    ids_seen = set()
    for t in np.arange(0, 6.0, 0.1):
        feed_cameras(perc, synth, rng, t, world, v_world, lambda _t: pose0,
                     bias=np.array([[0.04, 0.03], [-0.03, -0.04]]))
        bearing = math.degrees(math.atan2(*in_robot(world(t)[0], pose0, synth)[::-1]))
        both_seen += abs(bearing) < 20
        ids, pos, vel, _ = perc.pedestrians(t + 0.05)
        if t > 0.5:
            assert len(ids) == 1, f"t={t:.1f}: {len(ids)} tracks"
            ids_seen |= set(ids.tolist())
            assert np.linalg.norm(pos[0] - world(t + 0.05)[0]) < 0.15
            if t > 1.0:
                assert np.linalg.norm(vel[0] - v_world[0]) < 0.35
    assert both_seen >= 10  # the overlap was really crossed
    assert len(ids_seen) == 1
    if sync:  # one fused frame per tick, never two detections of one person
        assert len(calls) == 60 and max(calls) == 1
    else:
        assert len(calls) == 120


def test_turning_robot_keeps_world_velocities(synth):
    """The robot drives an arc (v = 0.5 m/s, ω = 0.6 rad/s) while a person walks straight:
    the world-frame velocity estimate stays right although the person swings across the
    cameras' images at up to ~2 m/s."""
    rng = np.random.default_rng(12)
    v, w = 0.5, 0.6

    def pose(t):  # exact unicycle arc from the origin, heading 0
        th = w * t
        return (v / w * math.sin(th), v / w * (1 - math.cos(th)), th)

    u = np.array([0.3, 1.0])
    world = lambda t: (np.array([4.0, -2.0]) + u * t)[None]  # noqa: E731
    perc = Perception()
    errs_v, errs_p, apparent = [], [], []
    for t in np.arange(0, 4.0, 0.1):
        feed_cameras(perc, synth, rng, t, world, u[None], pose)
        ids, pos, vel, _ = perc.pedestrians(t + 0.05)
        if t > 1.0 and len(ids):
            assert len(ids) == 1
            errs_v.append(np.linalg.norm(vel[0] - u))
            errs_p.append(np.linalg.norm(pos[0] - world(t + 0.05)[0]))
            # Velocity as the robot sees it (finite difference in its own frame).
            a = in_robot(world(t)[0], pose(t), synth)
            b = in_robot(world(t + 0.01)[0], pose(t + 0.01), synth)
            apparent.append(np.linalg.norm((b - a) / 0.01 - synth.rot(pose(t)[2]).T @ u))
    assert len(errs_v) >= 20
    assert min(apparent) > 1.0  # ego-motion is large compared with the tolerance below
    assert math.sqrt(np.mean(np.square(errs_v))) < 0.25
    assert math.sqrt(np.mean(np.square(errs_p))) < 0.08


def test_blind_spot_person_from_lidar_and_walls_in_world(synth):
    """Corridor along world x (walls y = ±1.6); the robot stands at (2, -0.3) facing +x
    rotated by 10°; a person walks behind it, where no camera looks."""
    rng = np.random.default_rng(13)
    pose = (2.0, -0.3, math.radians(10))
    u = np.array([0.8, 0.1])
    world = lambda t: np.array([-2.5, 0.4]) + u * t  # noqa: E731
    perc = Perception(seed=5)
    for t in np.arange(0, 2.0, 0.1):
        pts = synth.corridor_scan(rng, n=15000, pose_in_corridor=pose, people=[world(t)])
        perc.update_lidar(pts, t, pose)
        assert len(perc.last_blind_clusters) <= 1
    ids, pos, vel, stamp = perc.pedestrians(1.95)
    assert stamp == pytest.approx(1.9)
    assert len(ids) == 1
    assert np.linalg.norm(pos[0] - world(1.95)) < 0.12
    assert np.linalg.norm(vel[0] - u) < 0.3
    segs, wstamp = perc.walls(2.0)
    assert wstamp == pytest.approx(1.9)
    long = segs[np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1) > 3.0]
    assert len(long) >= 2
    np.testing.assert_allclose(np.abs(long[:, :, 1]), 1.6, atol=0.05)  # world-frame walls
    assert set(np.sign(long[:, 0, 1]).tolist()) == {-1.0, 1.0}


def test_lidar_does_not_double_a_person_the_cameras_see(synth):
    rng = np.random.default_rng(14)
    pose = (0.0, 0.0, 0.0)
    person = np.array([2.5, 0.3])
    perc = Perception()
    for t in np.arange(0, 1.5, 0.1):
        feed_cameras(perc, synth, rng, t, lambda _t: person[None], np.zeros((1, 2)),
                     lambda _t: pose)
        perc.update_lidar(synth.corridor_scan(rng, n=15000, people=[person]), t + 0.02, pose)
        assert len(perc.last_blind_clusters) == 0
    assert len(perc.last_clusters.centres) == 1  # the lidar did see them
    ids, pos, _, _ = perc.pedestrians(1.5)
    assert len(ids) == 1 and np.linalg.norm(pos[0] - person) < 0.1


def test_handoff_from_lidar_to_cameras_keeps_the_id(synth):
    """A person overtakes the standing robot: first seen behind it by the lidar only, then by
    the cameras. One id throughout."""
    rng = np.random.default_rng(15)
    pose = (0.0, 0.0, 0.0)
    u = np.array([1.2, 0.0])
    world = lambda t: (np.array([-3.5, 0.8]) + u * t)[None]  # noqa: E731
    perc = Perception(seed=1)
    ids_seen = set()
    for t in np.arange(0, 5.5, 0.1):
        perc.update_lidar(synth.corridor_scan(rng, n=12000, people=[world(t)[0]]), t, pose)
        feed_cameras(perc, synth, rng, t + 0.03, world, u[None], lambda _t: pose)
        ids, pos, vel, _ = perc.pedestrians(t + 0.09)
        if t > 0.5:
            assert len(ids) == 1, f"t={t:.1f}: {len(ids)} tracks at {pos}"
            ids_seen |= set(ids.tolist())
            assert np.linalg.norm(pos[0] - world(t + 0.09)[0]) < 0.2
    assert len(ids_seen) == 1


def test_lidar_mount_offset_and_yaw(synth):
    """A lidar mounted 0.1 m ahead and turned 90°: walls and clusters still land in odom."""
    class Mount:
        x, y, z, yaw = 0.1, 0.0, 0.45, math.pi / 2

    rng = np.random.default_rng(16)
    pose = (3.0, 0.5, 0.0)
    sensor_in_corridor = (3.1, 0.5, math.pi / 2)  # the scan is taken from the sensor's pose
    perc = Perception(lidar_mount=Mount())
    person = np.array([0.5, -0.5])
    for t in np.arange(0, 0.6, 0.1):
        perc.update_lidar(synth.corridor_scan(rng, n=15000, pose_in_corridor=sensor_in_corridor,
                                              people=[person]), t, pose)
    segs, _ = perc.walls(0.6)
    long = segs[np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1) > 3.0]
    np.testing.assert_allclose(np.abs(long[:, :, 1]), 1.6, atol=0.05)
    ids, pos, _, _ = perc.pedestrians(0.5)
    assert len(ids) == 1 and np.linalg.norm(pos[0] - person) < 0.12


def test_walls_persist_through_scans_without_them_and_reset_forgets_everything(synth):
    """The wall map keeps a wall a scan no longer sees (lidar blinded, here an empty scan)
    and ``reset`` clears walls and tracks alike."""
    rng = np.random.default_rng(5)
    perc = Perception(seed=5)
    pose = (1.0, -2.0, 0.7)
    perc.update_lidar(synth.corridor_scan(rng, n=15000, people=[(-2.0, 0.0)]), 0.0, pose)
    perc.update_lidar(synth.corridor_scan(rng, n=15000, people=[(-2.0, 0.0)]), 0.1, pose)
    assert len(perc.tracker) >= 1  # the person behind, in the cameras' blind spot
    perc.update_lidar(np.zeros((0, 3)), 0.2, pose)
    segs, stamp = perc.walls(0.25)
    assert stamp == 0.2
    # Both corridor walls y_c = ±1.6 (corridor frame = robot frame here), in the world.
    r = synth.rot(pose[2])
    n_w = (r @ np.array([[0.0, 1.0], [0.0, -1.0]]).T).T
    c_w = 1.6 + n_w @ pose[:2]
    resid = np.abs(segs @ n_w.T - c_w).max(axis=1)  # (K, 2)
    assert (resid.min(axis=1) < 0.03).all()
    assert {0, 1} <= set(resid.argmin(axis=1).tolist())
    perc.reset()
    segs, stamp = perc.walls(0.3)
    assert segs.shape == (0, 2, 2) and stamp == -math.inf
    assert perc.pedestrians(0.3)[1].shape == (0, 2) and len(perc.tracker) == 0


def test_wall_map_params_are_checked():
    with pytest.raises(ValueError, match="wall_map"):
        PerceptionParams(wall_map={"lifetime": 1.0})


def test_walls_are_refitted_once_per_wall_period_and_clusters_come_from_every_scan(synth, monkeypatch):
    """wall_period 0.3 s with 10 Hz scans: the fit runs on the scans at 0, 0.3, 0.6 … s only;
    the person behind the robot is still tracked from every scan, and the walls stay mapped."""
    import robot_link.perception.pipeline as pipeline

    fits = []
    real_fit = pipeline.fit_walls
    monkeypatch.setattr(pipeline, "fit_walls", lambda pts, lp, rng: (fits.append(1), real_fit(pts, lp, rng))[1])
    rng = np.random.default_rng(13)
    pose = (2.0, -0.3, math.radians(10))
    u = np.array([0.8, 0.1])
    world = lambda t: np.array([-2.5, 0.4]) + u * t  # noqa: E731
    perc = Perception(params=PerceptionParams(wall_period=0.3), seed=5)
    stamps = np.round(np.arange(0, 2.0, 0.1), 6)
    for t in stamps:
        perc.update_lidar(synth.corridor_scan(rng, n=15000, pose_in_corridor=pose, people=[world(t)]),
                          float(t), pose)
        assert len(perc.last_blind_clusters) == 1  # a cluster from every scan, refit or not
    assert len(fits) == 7  # 0, 0.3, …, 1.8 s
    ids, pos, vel, _ = perc.pedestrians(1.95)
    assert len(ids) == 1 and np.linalg.norm(pos[0] - world(1.95)) < 0.12
    segs, wstamp = perc.walls(2.0)
    assert wstamp == pytest.approx(1.9)  # the newest scan, which did not refit: the lidar is alive
    long = segs[np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1) > 3.0]
    np.testing.assert_allclose(np.abs(long[:, :, 1]), 1.6, atol=0.05)
    assert set(np.sign(long[:, 0, 1]).tolist()) == {-1.0, 1.0}


@pytest.mark.parametrize("period", [-0.1, math.nan, 1.5])
def test_a_wall_period_below_zero_or_beyond_the_map_memory_is_refused(period):
    with pytest.raises(ValueError, match="wall_period"):
        PerceptionParams(wall_period=period)
