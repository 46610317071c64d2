"""Wall map: collinear merging with closed-form expectations, lifetime, reset, and a drive
from the corridor centre to 0.5 m from a wall through the Mid-360 FOV model (conftest:
elevation -7°..52°, so the wall band above heads leaves the view near the wall)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot_link.perception import Perception, PerceptionParams, point_segment_distance
from robot_link.perception.wall_map import WallMap, WallMapParams, near_walls

PHI, ORIGIN = 0.4, np.array([2.0, -1.0])  # world = R(PHI) corridor + ORIGIN
HALF_WIDTH = 1.6


def seg(x0, y0, x1, y1):
    return np.array([[[x0, y0], [x1, y1]]], dtype=float)


def test_collinear_segments_merge_into_one_weighted_wall():
    m = WallMap()
    m.merge(seg(0, 1.0, 4, 1.0), [100], 0.0)
    # 1° tilt about x=4 and a +0.08 m offset: still the same wall; it extends the extent.
    tilt = math.radians(1.0)
    m.merge(np.array([[[3, 1.08 - math.tan(tilt)], [7, 1.08 + 3 * math.tan(tilt)]]]), [300], 1.0)
    assert len(m) == 1
    s = m.segments[0]
    # Weighted direction: (100·0° + 300·1°)/400 = 0.75° (unit vectors, tiny angles: ≈ exact).
    d = s[1] - s[0]
    assert math.degrees(math.atan2(d[1], d[0])) == pytest.approx(0.75, abs=0.01)
    # Weighted mean unit direction, line through the weighted midpoints (2, 1.0) and (5, 1.08 + tan 1°).
    d_avg = 100 * np.array([1.0, 0.0]) + 300 * np.array([math.cos(tilt), math.sin(tilt)])
    n = np.array([-d_avg[1], d_avg[0]]) / np.linalg.norm(d_avg)
    c_want = (100 * n @ [2, 1.0] + 300 * n @ [5, 1.08 + math.tan(tilt)]) / 400
    assert n @ s[0] == pytest.approx(c_want, abs=1e-9) and n @ s[1] == pytest.approx(c_want,
                                                                                      abs=1e-9)
    assert min(s[:, 0]) == pytest.approx(0.0, abs=1e-3) and max(s[:, 0]) == pytest.approx(7.0,
                                                                                         abs=1e-3)
    assert m.weights[0] == 400 and m.last_seen[0] == 1.0


def test_reversed_segment_still_merges():
    m = WallMap()
    m.merge(seg(0, 2, 3, 2), [10], 0.0)
    m.merge(seg(5, 2.02, 2, 2.02), [10], 0.1)
    assert len(m) == 1
    assert sorted(m.segments[0][:, 0]) == pytest.approx([0, 5])
    assert m.segments[0][:, 1] == pytest.approx([2.01, 2.01])


@pytest.mark.parametrize("other, why", [
    (seg(0, 1.0, 4, 1.0 + 4 * math.tan(math.radians(5))), "angle 5° > 3°"),
    (seg(0, 1.3, 4, 1.3), "offset 0.3 m > 0.1 m"),
    (seg(5, 1.0, 8, 1.0), "gap 1 m > 0.8 m (a doorway)"),
    (seg(0, -1.0, 4, -1.0), "the opposite wall"),
])
def test_distinct_walls_stay_apart(other, why):
    m = WallMap()
    m.merge(seg(0, 1.0, 4, 1.0), [50], 0.0)
    m.merge(other, [50], 0.0)
    assert len(m) == 2, why


def test_a_segment_bridging_two_walls_joins_them():
    m = WallMap()
    m.merge(np.concatenate([seg(0, 1, 2, 1), seg(5, 1, 7, 1)]), [20, 20], 0.0)
    assert len(m) == 2
    m.merge(seg(1.5, 1.0, 5.5, 1.0), [20], 0.1)
    assert len(m) == 1 and sorted(m.segments[0][:, 0]) == pytest.approx([0, 7])


def test_lifetime_forgets_walls_not_seen_again():
    m = WallMap(WallMapParams(lifetime=5.0))
    m.merge(seg(0, 1, 4, 1), [50], 0.0)
    m.merge(seg(0, -1, 4, -1), [50], 4.0)
    assert len(m) == 2
    m.merge(seg(0, -1, 4, -1), [50], 5.5)  # the y=1 wall was last seen 5.5 s ago
    assert len(m) == 1 and m.segments[0][0, 1] == pytest.approx(-1)
    m.merge(np.zeros((0, 2, 2)), np.zeros(0), 20.0)  # an empty scan still ages the map
    assert len(m) == 0


def test_weight_is_capped_so_the_map_still_moves():
    m = WallMap(WallMapParams(max_weight=100.0))
    m.merge(seg(0, 1.0, 4, 1.0), [1000], 0.0)
    m.merge(seg(0, 1.05, 4, 1.05), [100], 0.1)
    assert m.segments[0][0, 1] == pytest.approx(1.025)


def test_near_walls_closed_form():
    xy = np.array([[1.0, 0.14], [1.0, 0.16], [-0.1, 0.0], [-0.2, 0.0], [4.1, 0.1]])
    got = near_walls(xy, seg(0, 0, 4, 0), 0.15)
    # distances: 0.14, 0.16, 0.1, 0.2, hypot(0.1, 0.1) = 0.141
    assert got.tolist() == [True, False, True, False, True]
    assert near_walls(xy, np.zeros((0, 2, 2)), 0.15).tolist() == [False] * 5


@pytest.mark.parametrize("field, value", [("max_angle", -0.1), ("max_angle", 2.0),
                                          ("max_offset", math.nan), ("max_weight", 0.0),
                                          ("cluster_margin", math.inf), ("lifetime", -1.0)])
def test_bad_params_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        WallMapParams(**{field: value})
    WallMapParams(lifetime=math.inf)  # kept until reset: allowed


def test_bad_segments_are_a_value_error():
    with pytest.raises(ValueError, match="segments"):
        WallMap().merge(seg(0, 0, math.nan, 0), [1], 0.0)


# -- the drive to the wall, through the whole pipeline -------------------------------------

def to_world(p_c):
    c, s = math.cos(PHI), math.sin(PHI)
    return np.asarray(p_c, float) @ np.array([[c, -s], [s, c]]).T + ORIGIN


def true_lines():
    """Normals (2, 2) and offsets (2,) of the corridor walls y_c = ±HALF_WIDTH in the world."""
    n_c = np.array([[0.0, 1.0], [0.0, -1.0]])
    n_w = to_world(n_c) - ORIGIN
    return n_w, HALF_WIDTH + n_w @ ORIGIN


def drive(synth, lifetime, n_rays=4000, seed=3, people=()):
    """Drive from the corridor centre (0, 0) to (1.5, 1.1) - 0.5 m from the y_c = 1.6 wall -
    in 3 s, then stand 6 s; a 10 Hz scan each step. Returns the perception, the final world
    pose and the per-scan world cluster centres while standing."""
    rng = np.random.default_rng(seed)
    perc = Perception(params=PerceptionParams(wall_map=WallMapParams(lifetime=lifetime)),
                      seed=seed)
    heading = math.atan2(1.1, 1.5)
    standing = []
    for k in range(91):
        t = 0.1 * k
        a = min(t / 3.0, 1.0)
        xc, yc = 1.5 * a, 1.1 * a
        yaw = heading if t < 3.0 else 0.0  # turns to face along the wall on arrival
        pts = synth.corridor_scan(rng, n=n_rays, half_width=HALF_WIDTH,
                                  pose_in_corridor=(xc, yc, yaw), people=people)
        pose = (*to_world([xc, yc]), yaw + PHI)
        perc.update_lidar(pts, t, pose)
        if t > 3.0:
            c = perc.last_clusters.centres @ synth.rot(pose[2]).T + pose[:2]
            standing.append(c)
    return perc, np.array(pose), standing


def near_wall_distance(segments, robot_xy):
    """Distance from the robot to the nearest segment lying on the near (y_c = 1.6) wall."""
    n, c = true_lines()
    on = np.abs(segments @ n[0] - c[0]).max(axis=1) < 0.1
    if not on.any():
        return math.inf
    return float(point_segment_distance(robot_xy[None], segments[on]).min())


@pytest.fixture(scope="module")
def drives():
    from tests.robot_link.perception.conftest import corridor_scan, rot

    class S:
        pass
    s = S()
    s.corridor_scan, s.rot = staticmethod(corridor_scan), staticmethod(rot)
    person = [(3.5, 0.9)]  # 2 m ahead of the final pose, 0.7 m from the near wall
    return {"no_map": drive(s, lifetime=0.0, people=person),
            "map": drive(s, lifetime=60.0, people=person)}


def test_without_the_map_the_wall_beside_the_robot_is_lost(drives):
    perc, pose, _ = drives["no_map"]
    segs, stamp = perc.walls(9.1)
    assert stamp == pytest.approx(9.0)
    # True distance 0.5 m; the newest scan's fit sees the near wall only >~1 m ahead/behind.
    assert near_wall_distance(segs, pose[:2]) > 0.9


def test_with_the_map_the_wall_beside_the_robot_stays_known(drives):
    perc, pose, _ = drives["map"]
    segs, stamp = perc.walls(9.1)
    assert stamp == pytest.approx(9.0)
    assert near_wall_distance(segs, pose[:2]) == pytest.approx(0.5, abs=0.03)
    n, c = true_lines()
    # Every mapped wall lies on a true wall (both endpoints within 3 cm) ...
    resid = np.abs(segs @ n.T - c)  # (K, 2 endpoints, 2 walls)
    which = resid.max(axis=1).argmin(axis=1)
    assert resid.max(axis=1).min(axis=1).max() < 0.03
    # ... and collinear pieces merged: pieces of one wall never overlap (only gaps wider
    # than max_gap, e.g. sparse returns 10 m away, keep two pieces apart) ...
    assert set(which.tolist()) == {0, 1}
    d_c = to_world([[1.0, 0.0]])[0] - ORIGIN
    gap = WallMapParams().max_gap
    for wall in (0, 1):
        ext = np.sort(segs[which == wall] @ d_c - ORIGIN @ d_c, axis=1)
        ext = ext[np.argsort(ext[:, 0])]
        assert (ext[1:, 0] - ext[:-1, 1] > gap).all(), ext
    # ... and the near wall is one piece along the whole drive (x_c from 0 to 1.5).
    near = np.sort(segs[which == 0] @ d_c - ORIGIN @ d_c, axis=1)
    assert ((near[:, 0] < -0.5) & (near[:, 1] > 3.0)).sum() == 1


def test_wall_points_make_no_phantom_pedestrians_but_people_stay(drives):
    n, c = true_lines()
    phantoms = {}
    for name, (_, _, standing) in drives.items():
        dist = [np.abs(cs @ n[0] - c[0]) for cs in standing]
        phantoms[name] = sum(int((d < 0.3).sum()) for d in dist)
        person = to_world([3.5, 0.9])
        found = sum(bool((np.linalg.norm(cs - person, axis=1) < 0.25).any()) for cs in standing)
        assert found >= 0.8 * len(standing), name  # the real person 0.7 m off the wall stays
    # The fit alone (walls extended 1 m) leaves a phantom in ~5-10 % of the scans.
    assert phantoms["no_map"] > 0  # wall returns at body height beside the robot
    assert phantoms["map"] == 0


def test_reset_clears_the_map():
    perc = Perception()
    perc.update_lidar(np.zeros((0, 3)), 1.0, (0, 0, 0))
    perc.wall_map.merge(seg(0, 1, 4, 1), [50], 1.0)
    assert perc.walls(1.0)[0].shape == (1, 2, 2)
    perc.reset()
    segs, stamp = perc.walls(2.0)
    assert segs.shape == (0, 2, 2) and stamp == -math.inf and len(perc.tracker) == 0
