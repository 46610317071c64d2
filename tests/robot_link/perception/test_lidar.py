"""LiDAR stage: ceiling, RANSAC walls, blind-spot clusters (robot_link.perception.lidar)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robot_link.perception.lidar import (
    LidarParams,
    detect_clusters,
    estimate_ceiling,
    fit_walls,
    point_segment_distance,
    wall_band,
)


def long_walls(fit, min_length=3.0):
    keep = np.linalg.norm(fit.segments[:, 1] - fit.segments[:, 0], axis=1) >= min_length
    return fit.segments[keep], fit.normals[keep], fit.offsets[keep]


def test_params_validation_names_field():
    with pytest.raises(ValueError, match="inlier_dist"):
        LidarParams(inlier_dist=0.0)
    with pytest.raises(ValueError, match="body_z_max"):
        LidarParams(body_z_min=1.0, body_z_max=0.5)
    with pytest.raises(ValueError, match="ransac_iters"):
        LidarParams(ransac_iters=0)
    with pytest.raises(ValueError, match="points"):
        fit_walls(np.zeros((5, 2)))


def test_corridor_walls_recovered_within_centimetres(synth):
    rng = np.random.default_rng(0)
    pts = synth.corridor_scan(rng, n=20000, outlier_frac=0.05)
    fit = fit_walls(pts, rng=1)
    seg, nrm, off = long_walls(fit)
    # Two walls (one may be split where the scan thins out); every long segment is on one.
    ys = np.sort(seg[:, :, 1].mean(axis=1))
    assert ys.min() == pytest.approx(-1.6, abs=0.03) and ys.max() == pytest.approx(1.6, abs=0.03)
    assert np.all(np.abs(np.abs(ys) - 1.6) < 0.03)
    np.testing.assert_allclose(off, 1.6, atol=0.03)
    assert np.all(np.degrees(np.arccos(np.abs(nrm[:, 1]))) < 1.0)  # normals ⟂ to x
    # The segments span most of the visible corridor on both sides of the robot.
    for side in (-1, 1):
        on = seg[np.sign(seg[:, 0, 1]) == side]
        assert on[:, :, 0].min() < -6 and on[:, :, 0].max() > 6
    assert fit.ceiling == pytest.approx(2.8, abs=0.1)
    np.testing.assert_allclose(fit.distances, fit.offsets, atol=1e-9)  # robot between ends


@pytest.mark.parametrize("pose", [(0.0, 0.4, math.radians(20)), (2.0, -0.9, math.radians(-75)),
                                  (0.0, 0.0, math.radians(180))])
def test_walls_in_the_robot_frame_for_an_offset_turned_robot(synth, pose):
    rng = np.random.default_rng(1)
    pts = synth.corridor_scan(rng, n=20000, pose_in_corridor=pose)
    seg, nrm, off = long_walls(fit_walls(pts, rng=2), min_length=2.0)
    _, py, yaw = pose
    # Independent geometry: corridor wall y = ±1.6 seen from (px, py) heading yaw has, in
    # the robot frame, unit normal R(-yaw) (0, ±1) and offset 1.6 ∓ py.
    want = {+1: (1.6 - py), -1: (1.6 + py)}
    for side, dist in want.items():
        n_c = np.array([0.0, side])
        n_r = np.array([[math.cos(yaw), math.sin(yaw)], [-math.sin(yaw), math.cos(yaw)]]) @ n_c
        match = nrm @ n_r > math.cos(math.radians(1.0))
        assert match.any(), f"wall {side} not found"
        np.testing.assert_allclose(off[match], dist, atol=0.03)
    # Nothing else is long: no spurious wall.
    assert len(seg) <= 4


def test_people_and_furniture_below_the_band_make_no_wall(synth):
    rng = np.random.default_rng(2)
    crowd = [(x, y) for x in np.arange(-6, 7, 1.5) for y in (-0.6, 0.7)]
    boxes = [(-3.0, 1.2, 0.3, 1.0), (4.0, -1.1, 0.4, 0.8)]
    pts = synth.corridor_scan(rng, n=25000, people=crowd, boxes=boxes)
    fit = fit_walls(pts, rng=3)
    assert len(fit.segments)
    # Every segment lies on one of the two walls.
    np.testing.assert_allclose(np.abs(fit.segments[:, :, 1]), 1.6, atol=0.04)


def test_ransac_is_deterministic_for_a_seed(synth):
    pts = synth.corridor_scan(np.random.default_rng(3), n=8000)
    a, b = fit_walls(pts, rng=7), fit_walls(pts, rng=7)
    np.testing.assert_array_equal(a.segments, b.segments)


def test_empty_and_floor_only_scans_give_no_walls():
    assert fit_walls(np.zeros((0, 3))).segments.shape == (0, 2, 2)
    rng = np.random.default_rng(4)
    floor = np.column_stack([rng.uniform(-5, 5, 3000), rng.uniform(-5, 5, 3000),
                             np.full(3000, -0.45)])
    assert fit_walls(floor).segments.shape == (0, 2, 2)


def test_ceiling_estimate_and_fixed_ceiling():
    rng = np.random.default_rng(5)
    walls = rng.uniform(1.9, 3.1, 2000)
    ceiling = rng.normal(3.1, 0.02, 1500)
    assert estimate_ceiling(np.concatenate([walls, ceiling]), 1.9) == pytest.approx(3.05, abs=0.06)
    assert estimate_ceiling(walls, 1.9) is None  # no layer stands out
    # With a fixed ceiling, the band stops ceiling_margin below it.
    pts = np.column_stack([np.ones(4), np.zeros(4), np.array([1.5, 2.0, 2.3, 2.6]) - 0.45])
    band, c = wall_band(pts, LidarParams(ceiling_height=2.6, ceiling_margin=0.2))
    assert c == 2.6 and len(band) == 2


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_point_segment_distance_matches_dense_sampling(seed):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-5, 5, (6, 2))
    s = rng.uniform(-5, 5, (3, 2, 2))
    u = np.linspace(0, 1, 20001)
    samples = s[:, None, 0] + u[None, :, None] * (s[:, None, 1] - s[:, None, 0])  # (3, U, 2)
    brute = np.linalg.norm(p[:, None, None] - samples[None], axis=3).min(axis=2)
    np.testing.assert_allclose(point_segment_distance(p, s), brute, atol=1e-3)


def test_blind_spot_person_cluster_found(synth):
    rng = np.random.default_rng(6)
    person = (-2.0, 0.5)  # behind the robot, inside the corridor
    pts = synth.corridor_scan(rng, n=20000, people=[person], outlier_frac=0.01)
    fit = fit_walls(pts, rng=1)
    cl = detect_clusters(pts, fit.segments)
    assert len(cl.centres) == 1
    assert np.linalg.norm(cl.centres[0] - person) < 0.08
    assert 0.15 < cl.sizes[0] < 0.6 and cl.tops[0] > 1.5


def test_clusters_separate_people_and_reject_short_objects(synth):
    rng = np.random.default_rng(7)
    people = [(-2.5, -0.6), (-2.5, 0.6), (3.0, 0.0)]
    boxes = [(-4.0, 1.0, 0.25, 0.8)]  # a bin: footprint like a person's, too short
    pts = synth.corridor_scan(rng, n=30000, people=people, boxes=boxes, outlier_frac=0.0)
    cl = detect_clusters(pts, fit_walls(pts, rng=1).segments)
    assert len(cl.centres) == 3
    err = np.linalg.norm(cl.centres[:, None] - np.array(people)[None], axis=2).min(axis=0)
    assert err.max() < 0.1


def test_wall_points_are_not_people(synth):
    rng = np.random.default_rng(8)
    pts = synth.corridor_scan(rng, n=20000, outlier_frac=0.0)
    fit = fit_walls(pts, rng=1)
    assert len(detect_clusters(pts, fit.segments).centres) == 0
