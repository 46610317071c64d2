"""Camera stage: frames, FOV, person filtering, duplicate merging (perception.cameras)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robot_link.perception.cameras import (
    DEFAULT_CAMERAS,
    CameraExtrinsics,
    CameraParams,
    camera_to_robot,
    covered,
    detections_in_robot,
    in_fov,
    merge_duplicates,
    person_mask,
    robot_to_camera,
    robot_to_world,
)

finite = st.floats(-20, 20, allow_nan=False)
angle = st.floats(-math.pi, math.pi, allow_nan=False)


def homogeneous(yaw, tx, ty, tz=0.0):
    """4x4 homogeneous transform for a yaw about z and a translation, written out."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0, tx], [s, c, 0, ty], [0, 0, 1, tz], [0, 0, 0, 1.0]])


def test_extrinsics_validation_names_field():
    with pytest.raises(ValueError, match="fov"):
        CameraExtrinsics("a", 0.0, fov=0.0)
    with pytest.raises(ValueError, match="yaw"):
        CameraExtrinsics("a", float("nan"))
    with pytest.raises(ValueError, match="max_range"):
        CameraExtrinsics("a", 0.0, min_range=5.0, max_range=2.0)
    with pytest.raises(ValueError, match="name"):
        CameraExtrinsics("", 0.0)
    with pytest.raises(ValueError, match="merge_gate"):
        CameraParams(merge_gate=0.0)


def test_default_rig_is_the_papers():
    yaws = sorted(math.degrees(c.yaw) for c in DEFAULT_CAMERAS)
    assert yaws == pytest.approx([-33.0, 33.0])
    assert all(math.degrees(c.fov) == pytest.approx(114.0) for c in DEFAULT_CAMERAS)


def test_point_on_optical_axis_lands_along_camera_yaw():
    ext = CameraExtrinsics("left", math.radians(33), x=0.2, y=0.07, z=0.45)
    pos, vel = camera_to_robot(ext, [[3.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]])
    c, s = math.cos(math.radians(33)), math.sin(math.radians(33))
    np.testing.assert_allclose(pos[0], [0.2 + 3 * c, 0.07 + 3 * s, 0.45], atol=1e-12)
    np.testing.assert_allclose(vel[0], [c, s, 0.0], atol=1e-12)  # velocities only rotate


@settings(max_examples=60, deadline=None)
@given(yaw=angle, ox=finite, oy=finite, pts=st.lists(st.tuples(finite, finite, finite),
                                                       min_size=1, max_size=8))
def test_camera_to_robot_matches_homogeneous_matrix_and_inverts(yaw, ox, oy, pts):
    ext = CameraExtrinsics("c", yaw, x=ox, y=oy, z=0.3)
    p = np.array(pts)
    got, _ = camera_to_robot(ext, p)
    h = homogeneous(yaw, ox, oy, 0.3)
    want = (h @ np.column_stack([p, np.ones(len(p))]).T).T[:, :3]
    np.testing.assert_allclose(got, want, atol=1e-9)
    np.testing.assert_allclose(robot_to_camera(ext, got), p, atol=1e-9)
    # An isometry: pairwise distances survive.
    dp = np.linalg.norm(p[:, None] - p[None], axis=2)
    dg = np.linalg.norm(got[:, None] - got[None], axis=2)
    np.testing.assert_allclose(dg, dp, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(x=finite, y=finite, th=angle, phi=angle,
       pts=st.lists(st.tuples(finite, finite), min_size=1, max_size=6))
def test_robot_to_world_explicit_and_equivariant(x, y, th, phi, pts):
    p = np.array(pts)
    got, _ = robot_to_world((x, y, th), p)
    want = (homogeneous(th, x, y) @ np.column_stack([p, np.zeros(len(p)), np.ones(len(p))]).T).T
    np.testing.assert_allclose(got, want[:, :2], atol=1e-9)
    # Turning the whole scene about the world origin by phi turns the result by phi.
    r = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
    xr, yr = r @ [x, y]
    got2, _ = robot_to_world((xr, yr, th + phi), p)
    np.testing.assert_allclose(got2, got @ r.T, atol=1e-8)


def test_robot_to_world_rotates_velocities_only():
    _, v = robot_to_world((5.0, -2.0, math.pi / 2), np.zeros((1, 2)), np.array([[1.0, 0.0]]))
    np.testing.assert_allclose(v, [[0.0, 1.0]], atol=1e-12)
    with pytest.raises(ValueError, match="robot_pose"):
        robot_to_world((0.0, 0.0), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="robot_pose"):
        robot_to_world(("a", 0.0, 1.0), np.zeros((1, 2)))


def test_fov_and_range_limits():
    ext = CameraExtrinsics("c", 0.0, max_range=8.0)
    b = np.radians([0, 56.5, -56.5, 57.5, -57.5, 120, 180])
    p = np.column_stack([3 * np.cos(b), 3 * np.sin(b)])
    np.testing.assert_array_equal(in_fov(ext, p), [1, 1, 1, 0, 0, 0, 0])
    far = np.array([[7.9, 0.0], [8.1, 0.0], [0.2, 0.0]])
    np.testing.assert_array_equal(in_fov(ext, far), [1, 0, 0])


def test_the_rig_covers_the_front_half_plane_only():
    bearings = np.radians(np.arange(-180, 180, 2.0))
    p = 4.0 * np.column_stack([np.cos(bearings), np.sin(bearings)])
    seen = covered(DEFAULT_CAMERAS, p)
    deg = np.degrees(bearings)
    # ±33° ± 57° spans ±90° from the cameras' positions (slightly ahead of the centre).
    assert seen[np.abs(deg) <= 84].all()
    assert not seen[np.abs(deg) >= 96].any()


def test_person_mask_rejects_untracked_non_person_low_confidence_nan():
    conf = np.array([80, 80, 80, 20, np.nan, 40.0])
    ok = np.array([1, 0, 1, 1, 1, 1], bool)
    person = np.array([1, 1, 0, 1, 1, 1], bool)
    np.testing.assert_array_equal(person_mask(conf, ok, person, 40.0), [1, 0, 0, 0, 0, 1])
    with pytest.raises(ValueError, match="tracking_ok"):
        person_mask(conf, ok[:3], person, 40.0)
    with pytest.raises(ValueError, match="tracking_ok: expected booleans"):
        person_mask(conf, np.array([1, 2, 1, 1, 1, 1]), person, 40.0)  # raw tracking_state


def test_detections_in_robot_filters_and_transforms():
    ext = CameraExtrinsics("c", math.radians(-33), x=0.2, y=-0.07, z=0.45)
    pos = np.array([[2.0, 0.5, 0.1],   # kept
                    [2.0, 5.0, 0.1],   # outside the FOV (68° off axis)
                    [12.0, 0.0, 0.1],  # beyond max range
                    [np.nan, 0, 0],    # invalid depth
                    [3.0, -1.0, 0.0]])  # low confidence
    conf = np.array([90, 90, 90, 90, 10.0])
    det = detections_in_robot(ext, pos, np.zeros((5, 3)), conf, np.ones(5, bool),
                              np.ones(5, bool), CameraParams())
    np.testing.assert_array_equal(det.index, [0])
    c, s = math.cos(-math.radians(33)), math.sin(-math.radians(33))
    want = np.array([0.2 + c * 2.0 - s * 0.5, -0.07 + s * 2.0 + c * 0.5, 0.55])
    np.testing.assert_allclose(det.pos[0], want, atol=1e-12)
    assert det.std[0] == pytest.approx(0.05 + 0.015 * math.hypot(2.0, 0.5))
    with pytest.raises(ValueError, match="positions"):
        detections_in_robot(ext, np.zeros((2, 2)), None, [1, 1], [1, 1], [1, 1])
    with pytest.raises(ValueError, match="confidence"):
        detections_in_robot(ext, np.zeros((2, 3)), None, [1], [1, 1], [1, 1])


def test_merge_weighted_average_one_to_one():
    pos = np.array([[2.0, 0.0], [5.0, 1.0],        # camera 0
                    [2.2, 0.1], [5.0, 1.4], [9.0, 9.0]])  # camera 1
    conf = np.array([60.0, 50.0, 20.0, 50.0, 70.0])
    src = np.array([0, 0, 1, 1, 1])
    m = merge_duplicates(pos, conf, src, gate=0.5)
    assert len(m.pos) == 3
    np.testing.assert_array_equal(m.index, [0, 1, 0, 1, 2])
    np.testing.assert_allclose(m.pos[0], (60 * pos[0] + 20 * pos[2]) / 80)
    np.testing.assert_allclose(m.pos[1], [5.0, 1.2])
    np.testing.assert_allclose(m.pos[2], [9.0, 9.0])
    np.testing.assert_allclose(m.confidence, [60, 50, 70])
    np.testing.assert_allclose(m.weight, [80, 100, 70])


def test_merge_never_chains_side_by_side_people():
    # Two people 0.45 m apart, both seen by both cameras with small errors: a distance
    # clustering would chain all four detections into one; one-to-one matching keeps two.
    a, b = np.array([3.0, 0.0]), np.array([3.0, 0.45])
    pos = np.array([a, b, a + [0.05, 0.1], b + [0.05, 0.1]])
    m = merge_duplicates(pos, np.ones(4), [0, 0, 1, 1], gate=0.5)
    assert len(m.pos) == 2
    np.testing.assert_allclose(np.sort(m.pos[:, 1]), [0.05, 0.5], atol=1e-12)


def test_merge_same_camera_never_merges_and_gate_is_respected():
    pos = np.array([[1.0, 0.0], [1.1, 0.0], [1.0, 0.6]])
    assert len(merge_duplicates(pos, np.ones(3), [0, 0, 1], gate=0.5).pos) == 3
    assert len(merge_duplicates(pos[:2], np.ones(2), [0, 1], gate=0.05).pos) == 2
    empty = merge_duplicates(np.zeros((0, 2)), np.zeros(0), np.zeros(0))
    assert empty.pos.shape == (0, 2)
    with pytest.raises(ValueError, match="confidence"):
        merge_duplicates(pos, [1, 0, 1], [0, 1, 2])


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 10_000), shift=st.tuples(finite, finite))
def test_merge_invariant_to_order_and_translation(seed, shift):
    rng = np.random.default_rng(seed)
    people = rng.uniform(-6, 6, (5, 2))
    people = people[np.linalg.norm(people[:, None] - people[None], axis=2)
                    .__add__(np.eye(5) * 9).min(axis=1) > 1.2]
    pos = np.concatenate([people + rng.normal(0, 0.05, people.shape),
                          people + rng.normal(0, 0.05, people.shape)])
    conf = rng.uniform(40, 90, len(pos))
    src = np.repeat([0, 1], len(people))
    base = merge_duplicates(pos, conf, src)
    assert len(base.pos) == len(people)
    perm = rng.permutation(len(pos))
    other = merge_duplicates(pos[perm] + shift, conf[perm], src[perm])
    key = lambda p: p[np.lexsort(p.T[::-1])]  # noqa: E731
    np.testing.assert_allclose(key(other.pos - shift), key(base.pos), atol=1e-8)


def test_two_cameras_world_positions_without_duplicates(synth):
    """People at known world positions, a known robot pose: the stage recovers each one once."""
    rng = np.random.default_rng(3)
    pose = (4.0, -1.5, math.radians(130))
    # People placed in the robot frame (independent of the code), then taken to the world.
    rel = np.array([[3.0, 0.0], [2.5, 1.8], [2.0, -1.9], [4.0, 0.6], [-2.0, 0.0]])
    world = (synth.rot(pose[2]) @ rel.T).T + pose[:2]
    merged_in = []
    for k, ext in enumerate(DEFAULT_CAMERAS):
        pos, vel, conf, ok, person, seen = synth.zed_frame(
            world, np.zeros_like(world), pose, ext.yaw, (ext.x, ext.y), rng, noise=0.03)
        det = detections_in_robot(ext, pos, vel, conf, ok, person)
        xy, _ = robot_to_world(pose, det.pos[:, :2])
        merged_in.append((xy, det.confidence, np.full(len(xy), k)))
    xy, conf, src = (np.concatenate(v) for v in zip(*merged_in))
    assert len(xy) > 4  # the overlap really produced duplicates
    m = merge_duplicates(xy, conf, src, gate=0.5)
    assert len(m.pos) == 4  # the person behind the robot is in the blind spot
    err = np.linalg.norm(m.pos[:, None] - world[None, :4], axis=2).min(axis=1)
    assert err.max() < 0.12
