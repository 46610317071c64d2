"""Perception in the loop of a simulated trial: determinism, sensor timing, occlusion and the
tracks' error against the true pedestrian in the facing scenario."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from nav_core.sensing import SimModel, Truth, tracking_error
from nav_core.sim import TrialResult, run_trial
from robot_link.config import CameraExtrinsics
from robot_link.emulator.sensors import ZedCamera, ZedParams
from robot_link.sim_sensing import PerceptionObserver, PerceptionObservers, SensingParams

PERCEPTION = SimModel(sensing="perception")
# Fewer lidar rays keep the tests quick on a busy machine; walls and people are still found.
QUICK = SensingParams(lidar=dataclasses.replace(SensingParams().lidar, n_rays=600))


@pytest.fixture(scope="module")
def facing_pair():
    """The same PTSFM facing trial with perception, twice, and one of another seed."""
    obs = PerceptionObservers(QUICK)
    return [run_trial("facing", "PTSFM", seed=s, sim=PERCEPTION, observers=obs) for s in (4, 4, 5)]


def test_the_same_seed_gives_the_same_perception_trial_twice(facing_pair):
    a, b, c = facing_pair
    for f in dataclasses.fields(TrialResult):
        x = getattr(a, f.name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, getattr(b, f.name), err_msg=f.name)
    assert a.metrics.as_dict() == b.metrics.as_dict()
    n = min(len(a), len(c))  # another seed: other noise, other tracks
    assert not np.array_equal(a.track_pos[:n], c.track_pos[:n], equal_nan=True)


def test_facing_tracks_stay_close_to_the_true_pedestrian(facing_pair):
    for result in facing_pair:
        err = tracking_error(result)
        assert err.ticks > 100  # the encounter: within 8 m until passing
        assert err.position_rmse < 0.15  # ZED noise at 1-8 m: 2-12 cm along the line of sight
        assert err.velocity_rmse < 0.35
        assert 0.02 <= err.data_age <= 0.12  # 20-60 ms latency plus up to a frame period
        assert err.lag <= 0.15
        assert err.unseen_share < 0.1
        # 30 m away at the start: beyond the cameras' range, nobody is tracked yet
        assert np.isnan(result.track_pos[0]).all()


def test_perception_trials_reach_the_goal_without_collision(facing_pair):
    for result in facing_pair:
        assert result.reached_goal and not result.collided
        assert result.metrics.min_wall_clearance > 0.2


def test_sensors_deliver_frames_at_their_own_rates_after_their_latency():
    obs = PerceptionObserver(1, seed=0, dt=0.02, params=QUICK)
    walls = np.array([[[-5.0, 1.6], [40.0, 1.6]], [[-5.0, -1.6], [40.0, -1.6]]])
    seen_first = None
    for k in range(50):  # 1 s
        t = k * 0.02
        truth = Truth(t, (0.0, 0.0, 0.0), np.array([[6.0 - t, 0.3]]), np.array([[-1.0, 0.0]]),
                      walls, (0.0, 0.0, 0.0))
        seen = obs.observe(truth)
        if seen_first is None and len(seen.ped_pos):
            seen_first = k
    # cameras at 10 Hz each (from t = 0 and 0.04 s, 60 ms latency), lidar at 10 Hz from
    # 0.08 s (20 ms): by t = 0.98 s in are the frames sampled up to 0.90 and 0.84 s and the
    # scans up to 0.88 s
    assert obs.frames == {"camera": 10 + 9, "lidar": 9}
    # confirmed after 3 detections: frames sampled at 0, 0.04, 0.1 s, the last in at 0.16 s
    assert seen_first == 8
    assert len(seen.walls) >= 2
    assert seen.ped_pos[0] == pytest.approx([6.0 - 0.98, 0.3], abs=0.15)  # predicted to now
    assert seen.ped_vel[0] == pytest.approx([-1.0, 0.0], abs=0.4)


def test_a_person_behind_another_is_not_detected_until_they_step_out():
    cam = ZedCamera(CameraExtrinsics("zed", yaw=0.0), 2, ZedParams(p_detect=1.0))
    rng = np.random.default_rng(0)
    vel = np.zeros((2, 2))
    behind = np.array([[3.0, 0.0], [6.0, 0.1]])  # 1° apart; the nearer one covers ±4.8°
    objs = cam.frame(0.0, behind, vel, (0.0, 0.0, 0.0), rng)
    assert len(objs) == 1 and objs.position[0, 0] == pytest.approx(3.0, abs=0.2)
    aside = np.array([[3.0, 0.0], [6.0, 1.0]])  # 9.5° apart
    assert len(cam.frame(0.1, aside, vel, (0.0, 0.0, 0.0), rng)) == 2
    no_occlusion = ZedCamera(CameraExtrinsics("zed", yaw=0.0), 2,
                             ZedParams(p_detect=1.0, occlusion=False))
    assert len(no_occlusion.frame(0.0, behind, vel, (0.0, 0.0, 0.0), rng)) == 2


def test_sensing_params_refuse_bad_timing():
    with pytest.raises(ValueError, match="camera_period"):
        SensingParams(camera_period=0.0)
    with pytest.raises(ValueError, match="camera_offsets"):
        SensingParams(camera_offsets=(0.0,))
    with pytest.raises(ValueError, match="lidar_latency"):
        SensingParams(lidar_latency=math.nan)


def test_simlink_with_perception_observes_tracks_and_mapped_walls_not_the_truth():
    from robot_link.sim_link import SimLink

    link = SimLink("overtaking", seed=1, autostart=False, sim=PERCEPTION,
                   observers=PerceptionObservers(QUICK))
    try:
        assert len(link.observe().ped_pos) == 0  # nothing sensed before the first step
        link.set_pedestrians_active(True)
        for _ in range(25):  # 0.5 s
            link.command(0.5, 0.0)
            link.step()
        obs = link.observe()
        assert len(obs.ped_pos) == 1 and len(obs.walls) >= 1
        assert obs.ped_pos[0] == pytest.approx(obs.truth_ped_pos[0], abs=0.3)
        assert not np.array_equal(obs.ped_pos, obs.truth_ped_pos)  # noisy tracks, not the truth
        link.reset_perception()
        assert len(link.observe().ped_pos) == 0
    finally:
        link.close()


def test_simlink_with_the_scout_base_follows_the_command_with_its_lag():
    from nav_core.actuation import BaseResponse
    from robot_link.sim_link import SimLink

    base = BaseResponse(accel=100.0, alpha=100.0)
    link = SimLink("facing", seed=0, autostart=False, sim=SimModel(base=base))
    try:
        for k in range(1, 11):
            link.command(1.0, 0.0)
            link.step()
            assert link.world.robot.v == pytest.approx(1 - math.exp(-k * 0.02 / base.tau_v), rel=1e-9)
    finally:
        link.close()
