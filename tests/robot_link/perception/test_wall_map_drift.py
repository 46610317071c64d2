"""Wall map under odometry drift: the recency window in closed form, and a corridor trial
through the emulator's Mid-360 model (robot_link.emulator.sensors, in-process) with a
skid-steer's drifting wheel odometry, where the robot drives 8 s at 0.64 m from a wall -
inside the ~1.1 m where the band above heads leaves the view.

What the navigator needs is the wall relative to the robot now: the mapped walls seen
from the robot's odom pose, compared with the true walls seen from its true pose.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nav_core.dynamics import step_pose
from nav_core.scenarios import HALL_WIDTH, hall
from robot_link.config import LidarExtrinsics
from robot_link.emulator.sensors import OdomDrift, lidar_scan, odom_step
from robot_link.perception import Perception, PerceptionParams, point_segment_distance
from robot_link.perception.wall_map import WallMap, WallMapParams

DT, SCAN_EVERY = 0.02, 5  # 50 Hz odometry, 10 Hz scans, as the emulator
V, W_VEER, T_TRIAL = 1.0, 0.7, 20.0
H = HALL_WIDTH / 2
WALLS = hall(-5.0, 35.0, HALL_WIDTH)
DRIFT = OdomDrift(heading_bias=math.radians(2.0), scale=0.03, yaw_scale=0.05)


def rot(a):
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def seg(x0, y0, x1, y1):
    return np.array([[[x0, y0], [x1, y1]]], dtype=float)


# -- the recency window, closed form ---------------------------------------------------

def test_the_line_is_the_average_of_the_last_memory_seconds():
    m = WallMap(WallMapParams(memory=1.0))
    dt = 0.125  # exact in binary: the window holds exactly 9 scans
    for k in range(40):  # a wall creeping 2 cm per scan (odometry drifting sideways)
        m.merge(seg(0, 1 + 0.02 * k, 6, 1 + 0.02 * k), [100], k * dt)
        window = np.arange(max(k - 8, 0), k + 1)
        assert len(m) == 1
        assert m.segments[0][:, 1] == pytest.approx([1 + 0.02 * window.mean()] * 2, abs=1e-12)
        assert m.weights[0] == 100 * len(window)
    # Since first sight it would sit at the mean of all 40: 0.31 m behind the newest.
    assert m.segments[0][0, 1] - (1 + 0.02 * 39) == pytest.approx(-0.02 * 4)


def test_matching_follows_a_turning_wall_and_the_line_averages_the_window():
    m = WallMap(WallMapParams(memory=1.0))
    step = math.radians(1.0)  # 1° per scan: 9° over the window, far beyond max_angle = 3°
    for k in range(60):
        a = k * step
        d = np.array([math.cos(a), math.sin(a)])
        m.merge(np.array([[2 * d, 8 * d]]), [50], k * 0.125)
        assert len(m) == 1, k  # matched against the newest line (1° away), not the average
    angles = np.arange(51, 60) * step
    want = math.atan2(np.sin(angles).sum(), np.cos(angles).sum())  # mean of unit directions
    d = m.segments[0][1] - m.segments[0][0]
    assert math.atan2(d[1], d[0]) == pytest.approx(want, abs=1e-9)


def test_extents_are_the_hull_of_the_window_and_unseen_walls_keep_theirs():
    m = WallMap(WallMapParams(memory=1.0))
    m.merge(np.concatenate([seg(0, 1, 10, 1), seg(0, -1, 10, -1)]), [100, 100], 0.0)
    for k in range(1, 17):  # only 6..10 of the y=1 wall seen again, the y=-1 wall never
        m.merge(seg(6, 1, 10, 1), [40], k * 0.125)
    upper = int(np.argmax(m.segments[:, 0, 1]))
    assert sorted(m.segments[upper][:, 0]) == pytest.approx([6, 10])  # 0..6 forgotten after 1 s
    assert sorted(m.segments[1 - upper][:, 0]) == pytest.approx([0, 10])  # nothing newer: kept


def test_pieces_ahead_and_behind_keep_the_part_between_them():
    m = WallMap(WallMapParams(memory=1.0))
    m.merge(seg(0, 1, 8, 1), [100], 0.0)  # seen whole from afar
    for k in range(1, 25):  # then only 2 m apart around the robot (the band lost beside it)
        m.merge(np.concatenate([seg(0, 1, 3, 1), seg(5, 1, 8, 1)]), [30, 30], k * 0.125)
    assert len(m) == 1 and sorted(m.segments[0][:, 0]) == pytest.approx([0, 8])
    fresh = WallMap(WallMapParams(memory=1.0))
    fresh.merge(np.concatenate([seg(0, 1, 3, 1), seg(5, 1, 8, 1)]), [30, 30], 0.0)
    assert len(fresh) == 2  # what one such scan alone gives: a 2 m hole beside the robot


def test_origin_averages_the_pieces_about_the_sensor():
    # Two pieces of lines 1 m from the sensor at (0, 0), turned ±1.2° about it (the
    # heading drift between their scans); equal weights, so the mean direction is +x.
    dl = math.radians(1.2)

    def piece(a, x0, x1):
        n = np.array([-math.sin(a), math.cos(a)])
        d = np.array([math.cos(a), math.sin(a)])
        foot = n * 1.0
        # endpoints at x = x0, x1 on the line n·p = 1
        return np.array([[foot + d * ((x - foot[0]) / d[0]) for x in (x0, x1)]])

    pieces = np.concatenate([piece(dl, 0.5, 6.0), piece(-dl, -2.0, 0.0)])
    about = WallMap()
    about.merge(pieces, [10, 10], 0.0, origin=(0.0, 0.0))
    assert len(about) == 1 and about.segments[0][:, 1] == pytest.approx([1.0, 1.0], abs=1e-12)
    plain = WallMap()
    plain.merge(pieces, [10, 10], 0.0)
    # Without it, the midpoints' mean (x = 3.25 and -1) lends the turn a lever arm:
    # y = (1 + (3.25 + 1)/2 · sin 1.2°) / cos 1.2°.
    want = (1 + 2.125 * math.sin(dl)) / math.cos(dl)
    assert plain.segments[0][:, 1] == pytest.approx([want, want], abs=1e-12)
    with pytest.raises(ValueError, match="origin"):
        about.merge(pieces, [10, 10], 0.1, origin=(math.nan, 0.0))


@pytest.mark.parametrize("value", [0.0, -1.0, math.inf, math.nan])
def test_bad_memory_names_the_field(value):
    with pytest.raises(ValueError, match="memory"):
        WallMapParams(memory=value)
    with pytest.raises(ValueError, match="see_through"):
        WallMapParams(see_through=2.5)


def test_a_wall_the_scan_sees_through_is_dropped():
    def mapped():
        m = WallMap()  # max_offset 0.1 m, see_through 5
        m.merge(seg(0, 1, 4, 1), [50], 0.0)
        return m

    o = (0.0, 0.0)
    # Rays from the origin to (2, 1.5) cross y = 1 at x = 4/3: the wall is not there.
    m = mapped()
    assert m.clear_seen_through(o, np.tile([2.0, 1.5], (5, 1)), 1.0) == 1 and len(m) == 0
    for hits, why in ((np.tile([2.0, 1.5], (4, 1)), "4 < see_through rays"),
                      (np.tile([2.0, 1.08], (9, 1)), "0.08 m beyond: within max_offset"),
                      (np.tile([2.0, 0.5], (9, 1)), "the rays stop short of it"),
                      (np.tile([8.0, 1.5], (9, 1)), "they cross y = 1 at x = 5.3, past its end")):
        m = mapped()
        assert m.clear_seen_through(o, hits, 1.0) == 0 and len(m) == 1, why
    m = mapped()  # refit by this very scan: the scan's own fit wins
    assert m.clear_seen_through(o, np.tile([2.0, 1.5], (9, 1)), 0.0) == 0 and len(m) == 1
    off = WallMap(WallMapParams(see_through=0))
    off.merge(seg(0, 1, 4, 1), [50], 0.0)
    assert off.clear_seen_through(o, np.tile([2.0, 1.5], (9, 1)), 1.0) == 0 and len(off) == 1


def test_perception_drops_a_stale_wall_its_scan_sees_through():
    # A wall mapped 0.5 m inside the corridor (where odometry drift left an old sighting);
    # the next scan looks through it to the real wall and drops it, keeping the real ones.
    mount = LidarExtrinsics()
    perc = Perception(lidar_mount=mount)
    perc.wall_map.merge(seg(-2, H - 0.5, 6, H - 0.5), [300], 0.0)
    rng = np.random.default_rng(5)
    perc.update_lidar(lidar_scan(rng, (0.0, 0.0, 0.0), mount, WALLS, np.zeros((0, 2))).points, 0.1,
                      (0.0, 0.0, 0.0))
    segs, _ = perc.walls(0.1)
    assert len(segs) >= 2 and np.abs(np.abs(segs[..., 1]) - H).max() < 0.03


# -- a corridor trial with drifting odometry --------------------------------------------

def drift_bound(drift: OdomDrift, memory: float) -> tuple[float, float]:
    """What odometry can get wrong over one window of ``memory`` [s] at speed <= V and yaw
    rate <= W_VEER: heading by ω_e·M (ω_e = |bias| + |yaw_scale|·ω), position by the path's
    scale error s·V·M plus the heading error's sweep ∫ V ω_e τ dτ = V ω_e M²/2. About the
    robot the map's pieces are off by at most the position part (a rotation about the robot
    does not change a line's distance from it); returns (distance [m], angle [rad])."""
    w_e = abs(drift.heading_bias) + abs(drift.yaw_scale) * W_VEER
    return abs(drift.scale) * V * memory + V * w_e * memory ** 2 / 2, w_e * memory


def trial(drift: OdomDrift, wall_map: WallMapParams, seed: int = 0):
    """Drive the hall at V for T_TRIAL s: straight, veer left to y = 0.96 (0.64 m from the
    wall) at 3-6 s, along it to 14 s while a pedestrian passes on the right, back by 17 s.
    Per scan: true distance to the left wall, the mapped one's distance error [m] and
    direction error [rad] seen from the odom pose, the newest fit's line offset error [m],
    and the nearest mapped wall's distance minus the nearest true wall's [m]."""
    n = int(round(T_TRIAL / DT))
    t = np.arange(n) * DT

    def veer(t0, t1, a):
        return np.where((t >= t0) & (t < t1), a * np.sin(2 * np.pi * (t - t0) / (t1 - t0)), 0.0)

    omega = veer(3.0, 6.0, W_VEER) + veer(14.0, 17.0, -W_VEER)
    rng = np.random.default_rng(seed)
    mount = LidarExtrinsics()
    perc = Perception(params=PerceptionParams(wall_map=wall_map), seed=seed, lidar_mount=mount)
    true = odom = (0.0, 0.0, 0.0)
    rows = []
    for k in range(n):
        true = step_pose(*true, V, float(omega[k]), DT)
        odom, _ = odom_step(odom, V, float(omega[k]), DT, drift)
        if k % SCAN_EVERY != SCAN_EVERY - 1:
            continue
        stamp = (k + 1) * DT
        ped = np.array([[30.0 - 1.2 * stamp, -0.3]])
        perc.update_lidar(lidar_scan(rng, true, mount, WALLS, ped).points, stamp, odom)
        segs, _ = perc.walls(stamp)
        x, y, th = true
        n_left, along = rot(-th) @ [0.0, 1.0], rot(-th) @ [1.0, 0.0]  # true wall, robot frame
        d_true = H - y
        s_r = (segs - odom[:2]) @ rot(odom[2])  # mapped walls in the odom robot frame
        dist = point_segment_distance(np.zeros((1, 2)), s_r)[0]
        u = s_r[:, 1] - s_r[:, 0]
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        left = (np.abs(u @ along) > math.cos(math.radians(25))) & (s_r.mean(axis=1) @ n_left > 0)
        if left.any():
            j = np.flatnonzero(left)[np.argmin(dist[left])]
            e_d = dist[j] - d_true
            a = u[j] * np.sign(u[j] @ along)
            e_a = math.atan2(along[0] * a[1] - along[1] * a[0], along @ a)
        else:
            e_d, e_a = math.inf, math.nan
        fit = perc.last_wall_fit
        fresh = fit.offsets[fit.normals @ n_left > math.cos(math.radians(10))]
        e_fresh = fresh.min() - d_true if len(fresh) else math.nan
        e_near = (dist.min() if len(dist) else math.inf) - (H - abs(y))
        rows.append((d_true, e_d, e_a, e_fresh, e_near))
    return np.array(rows)


@pytest.fixture(scope="module")
def runs():
    return {"exact": trial(OdomDrift(), WallMapParams()),
            "drift": trial(DRIFT, WallMapParams()),
            "drift, seed 2": trial(DRIFT, WallMapParams(), seed=2),  # a stray piece to clear
            "drift, newest scan": trial(DRIFT, WallMapParams(lifetime=0.0)),
            "drift, since first sight": trial(DRIFT, WallMapParams(memory=T_TRIAL))}


def beside(r):
    """Scans with the robot within 1.0 m of the left wall (the band above heads is lost
    beside it within ~1.1 m)."""
    return r[:, 0] < 1.0


def test_the_trial_drives_beside_the_wall_and_the_newest_scan_loses_it(runs):
    r = runs["drift, newest scan"]
    assert beside(r).sum() >= 80  # 8+ s at 10 Hz
    assert r[beside(r), 0].min() == pytest.approx(0.64, abs=0.01)
    # The newest fit's line is right (the drift does not touch one scan) ...
    assert np.nanmax(np.abs(r[:, 3])) < 0.01
    # ... but its segments leave the wall beside the robot out: along it (0.64 m off) the
    # nearest piece is ahead or behind, at ~1.2 m.
    along = r[:, 0] < 0.7
    assert along.sum() >= 80 and r[along, 1].min() > 0.4 and np.median(r[along, 1]) > 0.5


def test_with_exact_odometry_the_map_is_as_good_as_the_fresh_line(runs):
    r = runs["exact"]
    assert np.abs(r[:, 1]).max() <= np.nanmax(np.abs(r[:, 3])) + 0.005
    assert np.abs(r[:, 4]).max() < 0.01


@pytest.mark.parametrize("run", ["drift", "drift, seed 2"])
def test_with_drift_and_band_loss_the_map_stays_within_one_window_of_drift(runs, run):
    r = runs[run]
    e_fresh = np.nanmax(np.abs(r[:, 3]))
    d_bound, a_bound = drift_bound(DRIFT, WallMapParams().memory)  # 6.5 cm, 4.0° for 1 s
    assert d_bound == pytest.approx(0.065, abs=0.001)
    # The wall beside the robot stays known (finite, the band loss bridged) and right to
    # the drift of one window, wherever the robot is - though the odom heading is 40° off
    # by the end, and the position ~0.6 m.
    assert np.isfinite(r[:, 1]).all()
    assert np.abs(r[:, 1]).max() <= e_fresh + d_bound
    assert np.abs(r[beside(r), 2]).max() <= a_bound + math.radians(0.5)
    # No mapped wall intrudes closer than the true nearest wall (no stale copies left behind).
    assert r[:, 4].min() >= -(e_fresh + d_bound)


def test_a_map_that_remembers_since_first_sight_fails_that_bound(runs):
    # What the window prevents: averaging every sighting lets the drift since first sight
    # in - the map's wall beside the robot ends up tens of cm off and turned.
    r = runs["drift, since first sight"]
    d_bound, a_bound = drift_bound(DRIFT, WallMapParams().memory)
    assert np.abs(r[:, 1]).max() > 4 * d_bound
    assert np.abs(r[beside(r), 2]).max() > 2 * a_bound
