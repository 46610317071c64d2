"""SimModel: the observer seam of the lockstep simulator, the base's response, odometry drift."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest

from nav_core import Params, Variant
from nav_core.actuation import BaseResponse, OdomDrift, odom_step
from nav_core.navigator import navigate_batch
from nav_core.sensing import IdealObserver, SimModel, Truth, match_tracks, tracking_error, world_to_odom
from nav_core.sim import _FAR, TrialResult, run_trial

EXACT_BASE = BaseResponse(tau_v=0.0, tau_omega=0.0, accel=100.0, alpha=100.0, odom=OdomDrift())


def test_an_ideal_observer_on_an_exact_base_reproduces_the_default_trial_bit_for_bit():
    a = run_trial("facing", "PTSFM", seed=2)
    b = run_trial("facing", "PTSFM", seed=2, sim=SimModel(base=EXACT_BASE))
    assert b.odom_pose is not None  # the observer path ran
    for name in ("robot_x", "robot_y", "robot_theta", "robot_v", "v_cmd", "omega_cmd", "ped_pos",
                 "f_soc", "pttc"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(b.track_pos, b.ped_pos)  # ideal sensing: the truth itself
    assert a.metrics.as_dict() == b.metrics.as_dict()


@pytest.mark.parametrize("variant", list(Variant))
def test_padding_rows_far_away_exert_exactly_zero_force(variant):
    rng = np.random.default_rng(1)
    b = 4
    x, y, th = rng.uniform(0, 10, b), rng.uniform(-1, 1, b), rng.uniform(-1, 1, b)
    v, w = rng.uniform(0, 1.5, b), rng.uniform(-0.5, 0.5, b)
    pos, vel = rng.uniform(0, 12, (b, 1, 2)), rng.uniform(-1.5, 1.5, (b, 1, 2))
    walls = np.array([[[0.0, 1.6], [40.0, 1.6]], [[0.0, -1.6], [40.0, -1.6]]])
    goal = np.tile([30.0, 0.0], (b, 1))
    params = Params(t_h=2.0) if variant in (Variant.PSFM, Variant.PTSFM) else Params()
    ref = navigate_batch(x, y, th, v, w, pos, vel, np.broadcast_to(walls, (b, 2, 2, 2)), goal,
                         params, variant)
    far_pos = np.concatenate([pos, np.full((b, 2, 2), _FAR)], axis=1)
    far_vel = np.concatenate([vel, np.zeros((b, 2, 2))], axis=1)
    far_wall = np.full((b, 1, 2, 2), _FAR)
    far_wall[..., 1, 0] += 1.0
    padded = navigate_batch(x, y, th, v, w, far_pos, far_vel,
                            np.concatenate([np.broadcast_to(walls, (b, 2, 2, 2)), far_wall], axis=1),
                            goal, params, variant)
    np.testing.assert_array_equal(padded.f_soc[:, 1:], 0.0)
    np.testing.assert_array_equal(padded.f_bnd[:, 2:], 0.0)
    np.testing.assert_array_equal(padded.v_cmd, ref.v_cmd)
    np.testing.assert_array_equal(padded.omega_cmd, ref.omega_cmd)


def test_the_base_follows_a_step_command_as_a_first_order_lag():
    base = BaseResponse(tau_v=0.15, tau_omega=0.10, accel=100.0, alpha=100.0)
    dt, v, w = 0.02, 0.0, 0.0
    for k in range(1, 51):
        v, w = base.step(v, w, 1.2, 0.8, dt)
        t = k * dt
        assert v == pytest.approx(1.2 * (1 - math.exp(-t / 0.15)), rel=1e-12)
        assert w == pytest.approx(0.8 * (1 - math.exp(-t / 0.10)), rel=1e-12)


def test_the_base_never_changes_speed_faster_than_its_acceleration_limits():
    base = BaseResponse(tau_v=0.15, tau_omega=0.10, accel=2.0, alpha=6.0)
    v, w = base.step(0.0, 0.0, 3.0, -2.5, 0.02)
    assert (v, w) == pytest.approx((0.04, -0.12))  # the lag asks for 0.37, 0.45


def test_bounded_feedback_is_the_command_within_its_bounds_of_the_measurement():
    base = BaseResponse(feedback="bounded", bound_v=0.5, bound_omega=1.0)
    assert base.integrated_from((1.2, 0.3), (1.0, -0.2)) == (1.2, 0.3)  # the base follows
    assert base.integrated_from((1.2, 0.3), (0.2, -1.5)) == (0.7, -0.5)  # it does not
    assert base.integrated_from((0.0, 0.0), (1.0, 2.0)) == (0.5, 1.0)
    assert BaseResponse(feedback="measured").integrated_from((1.2, 0.3), (0.2, -1.5)) == (0.2, -1.5)
    assert BaseResponse().integrated_from((1.2, 0.3), (0.2, -1.5)) == (1.2, 0.3)
    with pytest.raises(ValueError, match="bound_omega"):
        BaseResponse(bound_omega=-1.0)


def test_odometry_with_a_heading_bias_reports_the_arc_of_a_straight_drive():
    drift = OdomDrift(heading_bias=math.radians(0.5), scale=0.02)
    pose, dt, v = (0.0, 0.0, 0.0), 0.02, 1.0
    for _ in range(500):
        pose, reported = odom_step(pose, v, 0.0, dt, drift)
    t, vo, b = 500 * dt, v * 1.02, math.radians(0.5)
    radius = vo / b  # a circle of radius v/ω through the origin, heading +x
    assert pose[2] == pytest.approx(b * t, rel=1e-12)
    assert pose[0] == pytest.approx(radius * math.sin(b * t), rel=1e-9)
    assert pose[1] == pytest.approx(radius * (1 - math.cos(b * t)), rel=1e-9)
    assert reported == pytest.approx((vo, b))


def test_ideal_sensing_under_drift_keeps_the_geometry_relative_to_the_robot_exact():
    truth = Truth(1.0, (3.0, 0.2, 0.1), np.array([[8.0, -0.5], [5.0, 1.0]]),
                  np.array([[-1.2, 0.1], [0.0, 0.3]]),
                  np.array([[[0.0, 1.6], [30.0, 1.6]]]), (3.4, -0.3, 0.25))
    seen = IdealObserver().observe(truth)
    rel_true = truth.ped_pos - truth.pose[:2]
    rel_seen = seen.ped_pos - truth.odom_pose[:2]
    # in the robot's own frame both are the same points
    def in_robot(rel, th):
        c, s = math.cos(th), math.sin(th)
        return rel @ np.array([[c, -s], [s, c]])
    np.testing.assert_allclose(in_robot(rel_seen, truth.odom_pose[2]), in_robot(rel_true, truth.pose[2]),
                               atol=1e-12)
    np.testing.assert_allclose(np.hypot(*seen.ped_vel.T), np.hypot(*truth.ped_vel.T), rtol=1e-12)
    rot, off = world_to_odom(truth)
    np.testing.assert_allclose(rot @ truth.pose[:2] + off, truth.odom_pose[:2], atol=1e-12)


def test_tracks_are_matched_closest_first_each_used_once_within_the_gate():
    true = np.array([[0.0, 0.0], [2.0, 0.0], [9.0, 9.0]])
    tracks = np.array([[0.3, 0.0], [0.1, 0.0], [2.2, 0.1]])
    np.testing.assert_array_equal(match_tracks(tracks, true, gate=1.0), [1, 2, -1])
    np.testing.assert_array_equal(match_tracks(np.zeros((0, 2)), true), [-1, -1, -1])


def _synthetic_result(track_pos, track_vel, t, ped_pos, ped_vel, robot_x):
    return SimpleNamespace(t=t, ped_pos=ped_pos, ped_vel=ped_vel, track_pos=track_pos,
                           track_vel=track_vel, track_age=np.full(len(t), 0.06),
                           robot_xy=np.column_stack([robot_x, np.zeros(len(t))]),
                           goal=np.array([30.0, 0.0]))


def test_tracking_error_recovers_a_known_offset_a_known_delay_and_unseen_ticks():
    t = np.arange(0, 10, 0.02)
    robot_x = 1.0 * t
    ped = np.column_stack([20.0 - 1.2 * t, np.full(len(t), 0.4)])[:, None, :]
    vel = np.broadcast_to([-1.2, 0.0], ped.shape).copy()
    offset = ped + [0.0, 0.1]  # 10 cm sideways, everywhere
    r = tracking_error(_synthetic_result(offset, vel, t, ped, vel, robot_x))
    assert r.position_rmse == pytest.approx(0.1)
    assert r.velocity_rmse == pytest.approx(0.0, abs=1e-12)
    assert r.data_age == pytest.approx(0.06)
    # the encounter: within 8 m (from t = 12/2.2 s) until level with the robot (20/2.2 s)
    assert r.ticks == pytest.approx((20 / 2.2 - 12 / 2.2) / 0.02, abs=2)
    delayed = np.column_stack([20.0 - 1.2 * (t - 0.2), np.full(len(t), 0.4)])[:, None, :]
    hidden = delayed.copy()
    hidden[::4] = np.nan  # a quarter of the ticks unseen
    r = tracking_error(_synthetic_result(hidden, vel, t, ped, vel, robot_x))
    assert r.lag == pytest.approx(0.2)
    assert r.unseen_share == pytest.approx(0.25, abs=0.01)


def test_tracking_error_refuses_a_trial_without_tracks():
    result = run_trial("facing", "SFM", seed=0, metrics=False)
    assert result.track_pos is None
    with pytest.raises(ValueError, match="no tracks"):
        tracking_error(result)


def test_sim_model_names_and_bad_values():
    assert SimModel.named("perception", "scout").base == BaseResponse()
    assert SimModel.named().exact and SimModel.named("ideal", "scout").base_name == "scout"
    with pytest.raises(ValueError, match="sensing"):
        SimModel(sensing="lidar")
    with pytest.raises(ValueError, match="base"):
        SimModel.named("ideal", "tank")
    with pytest.raises(ValueError, match="tau_v"):
        BaseResponse(tau_v=-0.1)
    with pytest.raises(ValueError, match="observers"):
        run_trial("facing", "SFM", sim=SimModel(sensing="perception"))
    assert "sim" in {f.name for f in dataclasses.fields(TrialResult)}
