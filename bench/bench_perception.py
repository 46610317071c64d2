"""Perception accuracy and speed, stage by stage, on synthetic sensors with ground truth.

    .venv/bin/python bench/bench_perception.py [--seed N] [--quick]

Stages: cameras (frames + FOV + duplicate merge), tracker (CV Kalman, world frame),
LiDAR walls (RANSAC), LiDAR blind-spot clusters, the whole pipeline on a turning,
driving robot with people crossing the overlap and passing behind it, and the wall map
under wheel-odometry drift (robot_link.emulator.sensors.OdomDrift) on a drive 0.64 m
beside a wall, where the band above heads is out of view: the wall beside the robot as
seen from its odom pose vs the truth, the map vs the newest scan only (lifetime 0). Sensors are
simulated here: ZED detections with range-dependent noise, per-camera calibration bias,
dropouts and rejected objects; a Mid-360-like ray caster (360° x [-7°, 52°]) in a corridor
3.2 m wide with range noise and outliers. Times are medians per call on this machine.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nav_core.dynamics import step_pose  # noqa: E402
from robot_link.emulator.sensors import OdomDrift, odom_step  # noqa: E402
from robot_link.perception import (  # noqa: E402
    DEFAULT_CAMERAS,
    Perception,
    PerceptionParams,
    Tracker,
    detect_clusters,
    detections_in_robot,
    fit_walls,
    merge_duplicates,
    point_segment_distance,
    robot_to_world,
)
from robot_link.perception.wall_map import WallMapParams  # noqa: E402

HALF_WIDTH, CEILING, LIDAR_H = 1.6, 2.8, 0.45


def rot(th):
    return np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])


def rmse(e):
    e = np.asarray(e, dtype=float)
    return math.sqrt(np.mean(e ** 2)) if e.size else float("nan")


class Timer:
    def __init__(self):
        self.samples = []

    def __call__(self, fn, *a, **k):
        t0 = time.perf_counter()
        out = fn(*a, **k)
        self.samples.append(time.perf_counter() - t0)
        return out

    @property
    def ms(self):
        return 1e3 * float(np.median(self.samples)) if self.samples else float("nan")


# -- synthetic sensors ------------------------------------------------------------------

def zed(world_xy, pose, ext, rng, bias, drop=0.05):
    """One ZED frame of people at world (N, 2): (pos, vel, conf, ok, person, truth row)."""
    x, y, th = pose
    pr = (np.asarray(world_xy) - [x, y]) @ rot(th)
    pc = (pr - [ext.x, ext.y]) @ rot(ext.yaw)
    b = np.abs(np.arctan2(pc[:, 1], pc[:, 0]))
    r = np.hypot(pc[:, 0], pc[:, 1])
    seen = np.flatnonzero((b <= ext.fov / 2) & (r <= ext.max_range) & (r >= 0.3)
                          & (rng.random(len(pc)) > drop))
    m = len(seen)
    sd = (0.02 + 0.01 * r[seen])[:, None]
    pos = np.zeros((m, 3))
    pos[:, :2] = pc[seen] + bias + rng.normal(0, 1, (m, 2)) * sd
    conf = rng.uniform(50, 95, m)
    ok = rng.random(m) > 0.03          # SEARCHING objects: rejected
    low = rng.random(m) < 0.03         # low-confidence objects: rejected
    conf[low] = rng.uniform(5, 30, low.sum())
    return pos, np.zeros((m, 3)), conf, ok, np.ones(m, bool), seen, ok & ~low


def scan(rng, pose, people=(), n=18000, outliers=0.03, noise=0.02):
    """Mid-360-like scan in the corridor y ∈ ±HALF_WIDTH from world pose (x, y, θ)."""
    px, py, yaw = pose
    az = rng.uniform(-np.pi, np.pi, n)
    el = np.radians(rng.uniform(-7, 52, n))
    dl = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
    d = dl.copy()
    d[:, :2] = dl[:, :2] @ rot(yaw).T
    t = np.full(n, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for c in (-LIDAR_H / d[:, 2], (CEILING - LIDAR_H) / d[:, 2],
                  (HALF_WIDTH - py) / d[:, 1], (-HALF_WIDTH - py) / d[:, 1]):
            t = np.minimum(t, np.where(c > 0, c, np.inf))
        for cx, cy in people:
            ox, oy = px - cx, py - cy
            a = d[:, 0] ** 2 + d[:, 1] ** 2
            b = 2 * (d[:, 0] * ox + d[:, 1] * oy)
            disc = b * b - 4 * a * (ox * ox + oy * oy - 0.2 ** 2)
            tc = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
            z = tc * d[:, 2] + LIDAR_H
            t = np.minimum(t, np.where((disc > 0) & (tc > 0) & (z > 0) & (z < 1.75), tc, np.inf))
    ok = t < 40
    pts = dl[ok] * (t[ok] + rng.normal(0, noise, ok.sum()))[:, None]
    k = int(outliers * len(pts))
    out = np.column_stack([rng.uniform(-10, 10, k), rng.uniform(-3, 3, k),
                           rng.uniform(-LIDAR_H, CEILING - LIDAR_H, k)])
    return np.concatenate([pts, out])


def match(est, truth, gate=0.5):
    """(T,) index of the nearest estimate within gate for each truth row, -1 if none, and
    (T,) count of estimates within gate."""
    if not len(est) or not len(truth):
        return np.full(len(truth), -1), np.zeros(len(truth), int)
    d = np.linalg.norm(np.asarray(truth)[:, None] - np.asarray(est)[None], axis=2)
    near = d <= gate
    idx = np.where(near.any(axis=1), d.argmin(axis=1), -1)
    return idx, near.sum(axis=1)


# -- stages -------------------------------------------------------------------------------

def bench_cameras(rng, n_frames):
    timer = Timer()
    err, dup_raw, dup, miss, n_vis = [], 0, 0, 0, 0
    bias = rng.normal(0, 0.03, (len(DEFAULT_CAMERAS), 2))
    for _ in range(n_frames):
        pose = (rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-np.pi, np.pi))
        k = rng.integers(1, 7)
        bearing = rng.uniform(-np.radians(95), np.radians(95), k)
        rng_r = rng.uniform(0.8, 9.0, k)
        rel = np.column_stack([rng_r * np.cos(bearing), rng_r * np.sin(bearing)])
        sep = np.linalg.norm(rel[:, None] - rel[None], axis=2) + 9 * np.eye(k)
        rel = rel[[j for j in range(k) if (sep[j, :j] > 1.0).all()]]  # people >= 1 m apart
        k = len(rel)
        world = rel @ rot(pose[2]).T + pose[:2]
        frames, seen_by = [], np.zeros(k, int)
        for c, ext in enumerate(DEFAULT_CAMERAS):
            pos, vel, conf, ok, person, seen, accepted = zed(world, pose, ext, rng, bias[c])
            seen_by[seen[accepted]] += 1
            frames.append((ext, pos, vel, conf, ok, person))

        def stage(frames=frames, pose=pose):
            xy, w, src = [], [], []
            for c, (ext, pos, vel, conf, ok, person) in enumerate(frames):
                det = detections_in_robot(ext, pos, vel, conf, ok, person)
                p, _ = robot_to_world(pose, det.pos[:, :2])
                xy.append(p), w.append(det.confidence), src.append(np.full(len(p), c))
            return merge_duplicates(np.concatenate(xy), np.concatenate(w), np.concatenate(src))

        merged = timer(stage)
        vis = seen_by > 0
        idx, count = match(merged.pos, world[vis])
        n_vis += vis.sum()
        dup_raw += (seen_by[vis] > 1).sum()
        dup += (count > 1).sum()
        miss += (idx < 0).sum()
        err += [np.linalg.norm(merged.pos[i] - w) for i, w in zip(idx, world[vis]) if i >= 0]
    return [("cameras: 2 ZED frames -> robot -> world -> merge", f"{n_frames} frames",
             f"pos RMSE {100 * rmse(err):.1f} cm",
             f"dup {100 * dup_raw / n_vis:.0f}% -> {100 * dup / n_vis:.1f}%",
             f"miss {100 * miss / n_vis:.1f}%", f"{timer.ms:.3f} ms/frame pair")]


def walkers(rng, n, t, start_box=6.0, speed=1.2):
    """Pedestrians with Ornstein-Uhlenbeck velocities (they speed up, slow down, turn):
    positions (T, n, 2) and velocities (T, n, 2) on the time grid t."""
    dt = t[1] - t[0]
    v = np.zeros((len(t), n, 2))
    heading = rng.uniform(-np.pi, np.pi, n)
    v[0] = speed * np.column_stack([np.cos(heading), np.sin(heading)])
    mean = v[0].copy()
    for k in range(1, len(t)):
        v[k] = v[k - 1] + (mean - v[k - 1]) * dt / 2.0 + rng.normal(0, 0.5 * math.sqrt(dt), (n, 2))
    p = rng.uniform(-start_box, start_box, (n, 2)) + np.cumsum(v, axis=0) * dt
    return p, v


def bench_tracker(rng, seconds):
    rows = []
    for noise, rate in ((0.05, 10.0), (0.10, 10.0), (0.05, 20.0)):
        t = np.arange(0, seconds, 1.0 / rate)
        p, v = walkers(rng, 5, t)
        trk, timer = Tracker(), Timer()
        ep, ev, dup, n, ids_of = [], [], 0, 0, {}
        switches = 0
        for k, tk in enumerate(t):
            z = p[k] + rng.normal(0, noise, p[k].shape)
            z = z[rng.random(len(z)) > 0.05]  # missed detections
            timer(trk.update, z, tk)
            ids, pos, vel = trk.tracks(tk)
            if tk < 1.0:
                continue
            idx, count = match(pos, p[k])
            for j, i in enumerate(idx):
                n += 1
                dup += count[j] > 1
                if i >= 0:
                    ep.append(np.linalg.norm(pos[i] - p[k, j]))
                    ev.append(np.linalg.norm(vel[i] - v[k, j]))
                    if ids_of.get(j, ids[i]) != ids[i]:
                        switches += 1
                    ids_of[j] = ids[i]
        rows.append((f"tracker: 5 walkers, σ={100 * noise:.0f} cm, {rate:.0f} Hz",
                     f"{seconds:.0f} s",
                     f"pos RMSE {100 * rmse(ep):.1f} cm", f"vel RMSE {rmse(ev):.2f} m/s",
                     f"dup {100 * dup / max(n, 1):.1f}%, {switches} id sw., "
                     f"tracked {100 * len(ep) / max(n, 1):.0f}%", f"{timer.ms:.3f} ms/update"))
    return rows


def bench_walls(rng, n_scans):
    timer = Timer()
    off_err, ang_err, spurious, found = [], [], 0, 0
    for s in range(n_scans):
        pose = (0.0, rng.uniform(-0.9, 0.9), rng.uniform(-np.pi, np.pi))
        pts = scan(rng, pose)
        fit = timer(fit_walls, pts, rng=s)
        long = np.linalg.norm(fit.segments[:, 1] - fit.segments[:, 0], axis=1) >= 1.0
        for side in (1, -1):
            n_true = rot(-pose[2]) @ [0.0, side]
            want = HALF_WIDTH - side * pose[1]
            cos = fit.normals @ n_true
            sel = long & (cos > math.cos(math.radians(5)))
            if sel.any():
                found += 1
                off_err += list(fit.offsets[sel] - want)
                ang_err += list(np.degrees(np.arccos(np.clip(cos[sel], -1, 1))))
        along_wall = np.abs(np.abs(fit.normals @ (rot(-pose[2]) @ [0.0, 1.0])) - 1) < 0.01
        spurious += int((long & ~along_wall).sum())
    return [(f"lidar walls: RANSAC, {len(pts)} pts/scan", f"{n_scans} scans",
             f"offset RMSE {100 * rmse(off_err):.1f} cm (max {100 * np.max(np.abs(off_err)):.1f})",
             f"angle RMSE {rmse(ang_err):.2f}° (max {np.max(ang_err):.2f}°)",
             f"walls found {100 * found / (2 * n_scans):.0f}%, spurious {spurious}",
             f"{timer.ms:.2f} ms/scan")]


def bench_clusters(rng, n_scans):
    timer = Timer()
    err, hits, total, false = [], 0, 0, 0
    for s in range(n_scans):
        k = rng.integers(1, 3)
        people = np.column_stack([rng.uniform(-6, -0.8, k), rng.uniform(-1.3, 1.3, k)])
        if k == 2 and np.linalg.norm(people[0] - people[1]) < 0.7:
            people = people[:1]
        pts = scan(rng, (0.0, 0.0, 0.0), people=people)
        walls = fit_walls(pts, rng=s).segments
        cl = timer(detect_clusters, pts, walls)
        idx, _ = match(cl.centres, people, gate=0.3)
        total += len(people)
        hits += (idx >= 0).sum()
        err += [np.linalg.norm(cl.centres[i] - p) for i, p in zip(idx, people) if i >= 0]
        false += len(cl.centres) - len(set(idx[idx >= 0].tolist()))
    return [("lidar clusters: people behind the robot", f"{n_scans} scans",
             f"centre RMSE {100 * rmse(err):.1f} cm", f"recall {100 * hits / total:.0f}%",
             f"false {false / n_scans:.2f}/scan", f"{timer.ms:.2f} ms/scan")]


def bench_pipeline(rng, seconds):
    """Robot drives a slow S-curve along the corridor; one person walks toward it crossing
    the overlap diagonally, another overtakes it from behind (lidar -> cameras)."""
    v, dt = 0.6, 0.1

    def pose(t):
        th = 0.35 * math.sin(0.8 * t)
        x = v * t
        return (x, 0.4 * math.sin(0.8 * t) * 0.5 - 0.2, th)

    u = np.array([[-1.0, -0.15], [1.5, 0.0]])
    start = np.array([[7.0, 0.9], [-3.0, -0.8]])
    truth = lambda t: start + u * t  # noqa: E731
    perc = Perception()
    t_cam, t_lidar, t_query = Timer(), Timer(), Timer()
    bias = rng.normal(0, 0.03, (2, 2))
    ep, ev, dup, n, ids_of, switches = [], [], 0, 0, {}, 0
    for tk in np.arange(0, seconds, dt):
        world = truth(tk + 0.02)
        tl = tk + 0.02
        t_lidar(perc.update_lidar, scan(rng, pose(tl), people=world), tl, pose(tl))
        for c, ext in enumerate(DEFAULT_CAMERAS):
            ts = tk + 0.05 * c
            pos, vel, conf, ok, person, _, _ = zed(truth(ts), pose(ts), ext, rng, bias[c])
            t_cam(perc.update_cameras, ext.name, pos, vel, conf, ok, person, ts, pose(ts))
        now = tk + 0.07
        ids, pos, vel, _ = t_query(perc.pedestrians, now)
        if tk < 1.0:
            continue
        idx, count = match(pos, truth(now))
        near = np.linalg.norm(truth(now) - pose(now)[:2], axis=1) <= 7.5  # within sensor reach
        for j, i in enumerate(idx):
            if not near[j]:
                continue
            n += 1
            dup += count[j] > 1
            if i >= 0:
                ep.append(np.linalg.norm(pos[i] - truth(now)[j]))
                ev.append(np.linalg.norm(vel[i] - u[j]))
                if ids_of.get(j, ids[i]) != ids[i]:
                    switches += 1
                ids_of[j] = ids[i]
    return [("pipeline: S-curving robot, 2 people (<= 7.5 m)", f"{seconds:.0f} s",
             f"pos RMSE {100 * rmse(ep):.1f} cm", f"vel RMSE {rmse(ev):.2f} m/s",
             f"dup {100 * dup / max(n, 1):.1f}%, {switches} id sw., "
             f"tracked {100 * len(ep) / max(n, 1):.0f}%",
             f"cam {t_cam.ms:.2f} / lidar {t_lidar.ms:.1f} / query {t_query.ms:.3f} ms")]


def bench_wall_drift(rng, n_rays):
    """20 s at 1 m/s down the corridor: veer left at 3-6 s to 0.64 m from the wall, along
    it to 14 s, back by 17 s; odometry drifting 2°/s heading, 5 % yaw scale, 3 % scale
    (40° and ~0.6 m off by the end). Distance error of the left wall beside the robot
    (robot within 1 m of it), from the odom pose, vs the truth."""
    drift = OdomDrift(heading_bias=math.radians(2.0), yaw_scale=0.05, scale=0.03)
    dt, n = 0.02, 1000
    t = np.arange(n) * dt

    def veer(t0, t1, a):
        return np.where((t >= t0) & (t < t1), a * np.sin(2 * np.pi * (t - t0) / (t1 - t0)), 0.0)

    omega = veer(3.0, 6.0, 0.7) + veer(14.0, 17.0, -0.7)
    rows = []
    for label, d, wm in (("exact odom, map", OdomDrift(), WallMapParams()),
                         ("drift, map (memory 1 s)", drift, WallMapParams()),
                         ("drift, map since first sight", drift, WallMapParams(memory=30.0)),
                         ("drift, newest scan (lifetime 0)", drift, WallMapParams(lifetime=0.0))):
        scan_rng = np.random.default_rng(rng.integers(1 << 31))
        perc, timer = Perception(params=PerceptionParams(wall_map=wm)), Timer()
        true = odom = (0.0, 0.0, 0.0)
        err, ang = [], []
        for k in range(n):
            true = step_pose(*true, 1.0, float(omega[k]), dt)
            odom, _ = odom_step(odom, 1.0, float(omega[k]), dt, d)
            if k % 5 != 4:
                continue
            stamp = (k + 1) * dt
            timer(perc.update_lidar, scan(scan_rng, true, n=n_rays), stamp, odom)
            if HALF_WIDTH - true[1] >= 1.0:
                continue
            segs, _ = perc.walls(stamp)
            s_r = (segs - odom[:2]) @ rot(odom[2])  # robot frame, as the navigator sees them
            along, left = rot(-true[2]) @ [1.0, 0.0], rot(-true[2]) @ [0.0, 1.0]
            u = s_r[:, 1] - s_r[:, 0]
            u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)
            sel = (np.abs(u @ along) > math.cos(math.radians(25))) & (s_r.mean(axis=1) @ left > 0)
            dist = point_segment_distance(np.zeros((1, 2)), s_r[sel])[0]
            if not len(dist):
                err.append(math.inf)
                continue
            j = int(np.argmin(dist))
            err.append(dist[j] - (HALF_WIDTH - true[1]))
            a = u[sel][j] * np.sign(u[sel][j] @ along)
            ang.append(math.degrees(abs(math.atan2(along[0] * a[1] - along[1] * a[0], along @ a))))
        e = np.abs(np.array(err))
        fin = e[np.isfinite(e)]
        rows.append((f"wall beside robot: {label}", f"{len(e)} scans <1 m",
                     f"dist err max {100 * fin.max():.1f} cm (RMSE {100 * rmse(fin):.1f})"
                     if len(fin) else "-",
                     f"angle max {max(ang, default=math.nan):.1f}°",
                     f"lost (err > 30 cm) {100 * np.mean(e > 0.3):.0f}%",
                     f"{timer.ms:.1f} ms/scan"))
    return rows


def print_table(rows):
    head = ("stage", "data", "position", "velocity / angle", "association", "time per call")
    widths = [max(len(str(r[k])) for r in rows + [head]) for k in range(len(head))]
    line = "  ".join(h.ljust(w) for h, w in zip(head, widths))
    print(line)
    print("-" * len(line))
    for r in rows:
        print("  ".join(str(c).ljust(w) for c, w in zip(r, widths)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="fewer frames (a smoke run)")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    q = 0.2 if args.quick else 1.0
    rows = []
    rows += bench_cameras(rng, int(2000 * q))
    rows += bench_tracker(rng, 60.0 * q)
    rows += bench_walls(rng, int(40 * q))
    rows += bench_clusters(rng, int(60 * q))
    rows += bench_pipeline(rng, 14.0)
    rows += bench_wall_drift(rng, 6000 if args.quick else 18000)
    print(f"pedsafe perception benchmark (seed {args.seed}; synthetic sensors with ground truth)")
    print_table(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
