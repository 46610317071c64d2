"""Tracker: CV Kalman filter maths, association, birth/death, ids (perception.tracking)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import solve_discrete_are

from robot_link.perception.tracking import Tracker, TrackerParams


def reference_kf(zs, ts, q, r, v0):
    """Textbook single-target CV Kalman filter, one axis pair at a time, written from scratch
    (F = [[1, dt], [0, 1]], Q = q [[dt³/3, dt²/2], [dt²/2, dt]], H = [1, 0])."""
    out_x, out_p = [], []
    xs = [np.array([zs[0][k], 0.0]) for k in range(2)]
    ps = [np.diag([r * r, v0 * v0]) for _ in range(2)]
    t = ts[0]
    out_x.append(np.array([xs[0][0], xs[1][0], xs[0][1], xs[1][1]]))
    out_p.append([p.copy() for p in ps])
    for z, tk in zip(zs[1:], ts[1:]):
        dt = tk - t
        t = tk
        f = np.array([[1.0, dt], [0.0, 1.0]])
        qq = q * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
        for k in range(2):
            x = f @ xs[k]
            p = f @ ps[k] @ f.T + qq
            s = p[0, 0] + r * r
            gain = p[:, 0] / s
            xs[k] = x + gain * (z[k] - x[0])
            ps[k] = (np.eye(2) - np.outer(gain, [1.0, 0.0])) @ p
        out_x.append(np.array([xs[0][0], xs[1][0], xs[0][1], xs[1][1]]))
        out_p.append([p.copy() for p in ps])
    return out_x, out_p


def walk(p0, v, ts):
    return np.asarray(p0) + np.outer(ts, v)


def test_params_validation_names_field():
    with pytest.raises(ValueError, match="n_birth"):
        TrackerParams(n_birth=0)
    with pytest.raises(ValueError, match="accel_psd"):
        TrackerParams(accel_psd=-1.0)
    with pytest.raises(ValueError, match="det_xy"):
        Tracker().update(np.zeros((2, 3)), 0.0)
    with pytest.raises(ValueError, match="std"):
        Tracker().update(np.zeros((1, 2)), 0.0, std=[0.0])


def test_filter_matches_textbook_kalman_filter():
    rng = np.random.default_rng(1)
    par = TrackerParams(n_birth=1, accel_psd=0.7, meas_std=0.1, init_speed_std=1.5)
    ts = np.cumsum(rng.uniform(0.05, 0.15, 40))
    zs = walk([1.0, 2.0], [0.8, -0.4], ts) + rng.normal(0, 0.1, (40, 2))
    trk = Tracker(par)
    ref_x, ref_p = reference_kf(zs, ts, 0.7, 0.1, 1.5)
    for k, (z, t) in enumerate(zip(zs, ts)):
        trk.update(z[None], t)
        ids, pos, vel = trk.tracks(t)
        assert ids.tolist() == [1]
        np.testing.assert_allclose(pos[0], ref_x[k][:2], atol=1e-9)
        np.testing.assert_allclose(vel[0], ref_x[k][2:], atol=1e-9)
        cov = trk.covariances(t)[0]
        np.testing.assert_allclose(cov[np.ix_([0, 2], [0, 2])], ref_p[k][0], atol=1e-9)
        np.testing.assert_allclose(cov[np.ix_([1, 3], [1, 3])], ref_p[k][1], atol=1e-9)
    # tracks(now) is the constant-velocity prediction.
    ids, pos, vel = trk.tracks(ts[-1] + 0.5)
    np.testing.assert_allclose(pos[0], ref_x[-1][:2] + 0.5 * ref_x[-1][2:], atol=1e-9)


def steady_state_std(q, r, dt):
    """Posterior std per axis (position, velocity) of the steady-state CV Kalman filter,
    from scipy's discrete algebraic Riccati equation."""
    f = np.array([[1.0, dt], [0.0, 1.0]])
    qq = q * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
    prior = solve_discrete_are(f.T, np.array([[1.0], [0.0]]), qq, np.array([[r * r]]))
    gain = prior[:, 0] / (prior[0, 0] + r * r)
    post = prior - np.outer(gain, prior[0])
    return math.sqrt(post[0, 0]), math.sqrt(post[1, 1])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_converges_to_true_position_and_velocity(seed):
    rng = np.random.default_rng(seed)
    par = TrackerParams(accel_psd=0.5, meas_std=0.05)
    ts = np.arange(0, 8, 0.1)
    truth = walk([-3.0, 1.0], [1.2, 0.3], ts)
    trk = Tracker(par)
    errs_p, errs_v, errs_raw = [], [], []
    for t, p in zip(ts, truth):
        z = p[None] + rng.normal(0, 0.05, (1, 2))
        trk.update(z, t)
        ids, pos, vel = trk.tracks(t)
        if t > 2.0:
            assert len(ids) == 1
            errs_p.append(np.linalg.norm(pos[0] - p))
            errs_v.append(np.linalg.norm(vel[0] - [1.2, 0.3]))
            errs_raw.append(np.linalg.norm(z[0] - p))
    rmse = lambda e: math.sqrt(np.mean(np.square(e)))  # noqa: E731
    sp, sv = steady_state_std(0.5, 0.05, 0.1)
    # A model-consistent filter's 2-D RMSE is about sqrt(2) x its per-axis std (the truth
    # here does not accelerate, so it should not exceed it), and it beats the raw detections.
    assert rmse(errs_p) < 1.25 * math.sqrt(2) * sp
    assert rmse(errs_p) < 0.9 * rmse(errs_raw)
    assert rmse(errs_v) < 1.25 * math.sqrt(2) * sv
    assert rmse(errs_v) < 0.3


def test_birth_after_n_hits_and_death_after_timeout():
    par = TrackerParams(n_birth=3, t_death=1.0)
    trk = Tracker(par)
    for k, t in enumerate([0.0, 0.1, 0.2]):
        got = trk.update([[2.0 + 0.1 * k, 0.0]], t)
        assert len(trk.tracks(t)[0]) == (1 if k == 2 else 0)
        assert got.tolist() == [1 if k == 2 else 0]
    assert trk.tracks(1.2)[0].tolist() == [1]   # coasting, 1.0 s after the last hit
    assert trk.tracks(1.25)[0].tolist() == []   # dead
    trk.update(np.zeros((0, 2)), 1.3)
    assert len(trk) == 0
    # Ids are never reused.
    for t in (2.0, 2.1, 2.2):
        trk.update([[2.0, 0.0]], t)
    assert trk.tracks(2.2)[0].tolist() == [2]


def test_random_clutter_rarely_confirms_and_the_person_is_kept():
    """3 random false detections per 10 Hz frame over 20 m x 20 m, 20 runs of 10 s: false
    confirmed tracks stay rare (they need 3 hits inside a moving gate within 0.25 s gaps)."""
    false_ids = 0
    for seed in range(20):
        rng = np.random.default_rng(seed)
        trk = Tracker()
        person_ids = set()
        for t in np.arange(0, 10, 0.1):
            p = np.array([-4.0 + 0.8 * t, 1.0])
            trk.update(np.vstack([p + rng.normal(0, 0.05, 2), rng.uniform(-10, 10, (3, 2))]), t)
            ids, pos, _ = trk.tracks(t)
            near = np.linalg.norm(pos - p, axis=1) < 0.3
            person_ids |= set(ids[near].tolist())
            if t > 0.5:
                assert near.sum() == 1
        assert len(person_ids) == 1
        false_ids += trk._next_id - 1 - len(person_ids)
    assert false_ids / 20 < 0.25


def test_outliers_do_not_create_tracks_or_pull_the_person():
    rng = np.random.default_rng(5)
    trk = Tracker()
    ts = np.arange(0, 6, 0.1)
    truth = walk([0.0, 0.0], [1.0, 0.0], ts)
    errs = []
    for t, p in zip(ts, truth):
        z = [p + rng.normal(0, 0.08, 2)]
        if rng.random() < 0.3:  # an outlier far from anyone
            z.append(p + rng.choice([-1, 1]) * rng.uniform(2.5, 6, 2))
        trk.update(np.array(z), t)
        ids, pos, _ = trk.tracks(t)
        if t > 1.0:
            assert ids.tolist() == [1]
            errs.append(np.linalg.norm(pos[0] - p))
    assert max(errs) < 0.25


def test_occlusion_keeps_the_id():
    rng = np.random.default_rng(6)
    trk = Tracker(TrackerParams(t_death=1.0))
    ts = np.arange(0, 5, 0.1)
    truth = walk([-2.0, 1.0], [1.0, -0.2], ts)
    hidden = (ts > 2.0) & (ts < 2.75)  # occluded for 0.7 s
    for t, p, h in zip(ts, truth, hidden):
        z = np.zeros((0, 2)) if h else (p + rng.normal(0, 0.05, 2))[None]
        trk.update(z, t)
        ids, pos, _ = trk.tracks(t)
        if t > 0.5:
            assert ids.tolist() == [1]
            assert np.linalg.norm(pos[0] - p) < (0.35 if h else 0.2)


def test_crossing_people_keep_their_ids():
    rng = np.random.default_rng(7)
    trk = Tracker()
    ts = np.arange(0, 6, 0.1)
    # Paths cross at right angles; the people pass 0.5 m apart at t = 3.
    a = walk([-3.0, -3.25], [1.0, 1.0], ts)
    b = walk([3.0, -2.75], [-1.0, 1.0], ts)
    seen = {}
    for t, pa, pb in zip(ts, a, b):
        z = np.array([pa, pb]) + rng.normal(0, 0.05, (2, 2))
        trk.update(z[rng.permutation(2)], t)
        ids, pos, vel = trk.tracks(t)
        if t > 1.0:
            assert len(ids) == 2
            for i, p in zip(ids, pos):
                who = "a" if np.linalg.norm(p - pa) < np.linalg.norm(p - pb) else "b"
                assert seen.setdefault(int(i), who) == who
    assert sorted(seen.values()) == ["a", "b"]


def test_late_detection_is_used_and_stale_one_dropped():
    trk = Tracker(TrackerParams(n_birth=1, max_lag=0.25))
    for t in np.arange(0, 2.01, 0.1):
        trk.update([[t, 0.0]], t)
    before = trk.tracks(2.0)[1][0].copy()
    # A detection sampled 0.1 s ago arrives now: used, state time stays at 2.0.
    got = trk.update([[1.9, 0.3]], 1.9)
    assert got.tolist() == [1]
    after = trk.tracks(2.0)[1][0]
    assert after[1] > before[1] + 0.01  # pulled toward y = 0.3
    assert trk.update([[1.0, 0.0]], 1.5).tolist() == [-1]
    assert trk.dropped_stale == 1


def test_birth_exclusion_suppresses_a_late_duplicate():
    trk = Tracker()
    for t in (0.0, 0.1, 0.2, 0.3):
        trk.update([[2.0, 0.0]], t)
    # Two detections at once near one confirmed track: one is assigned, the other is too
    # close to become a new person.
    trk.update([[2.0, 0.02], [2.2, 0.1]], 0.4)
    assert len(trk) == 1


@settings(max_examples=25, deadline=None)
@given(phi=st.floats(-math.pi, math.pi), dx=st.floats(-50, 50), dy=st.floats(-50, 50),
       seed=st.integers(0, 1000))
def test_rigid_motion_of_the_world_moves_the_tracks_alike(phi, dx, dy, seed):
    """Isotropic noise models: rotating and shifting every detection rotates/shifts the
    estimated positions and rotates the velocities, ids unchanged."""
    rng = np.random.default_rng(seed)
    ts = np.arange(0, 2, 0.1)
    a, b = walk([0, 0], [1.0, 0.2], ts), walk([3, 2], [-0.5, 0.8], ts)
    r = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
    t1, t2 = Tracker(), Tracker()
    for t, pa, pb in zip(ts, a, b):
        z = np.array([pa, pb]) + rng.normal(0, 0.05, (2, 2))
        t1.update(z, t)
        t2.update(z @ r.T + [dx, dy], t)
    i1, p1, v1 = t1.tracks(2.0)
    i2, p2, v2 = t2.tracks(2.0)
    assert i1.tolist() == i2.tolist() == [1, 2]
    np.testing.assert_allclose(p2, p1 @ r.T + [dx, dy], atol=1e-6)
    np.testing.assert_allclose(v2, v1 @ r.T, atol=1e-6)
