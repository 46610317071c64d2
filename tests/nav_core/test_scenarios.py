"""Corridor scenarios: geometry, jitter, determinism, validation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nav_core.scenarios import CROWD_MAX, HALL_WIDTH, SCENARIOS, Scenario, make_scenario


def _hall_half_width(sc: Scenario) -> float:
    ys = np.abs(sc.walls[..., 1])
    return float(ys.min())


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_scenario_is_well_formed(name):
    sc = make_scenario(name, np.random.default_rng(0))
    assert sc.name == name
    assert sc.walls.ndim == 3 and sc.walls.shape[1:] == (2, 2)
    assert sc.ped_start.shape == sc.ped_goal.shape == (sc.n_peds, 2)
    assert sc.duration > 0 and sc.goal_radius > 0
    half = _hall_half_width(sc)
    # Everyone starts inside the hall, clear of the walls by more than a body radius.
    assert np.all(np.abs(sc.ped_start[:, 1]) < half - 0.25)
    assert abs(sc.robot_start[1]) < half - 0.35
    assert sc.robot_start[2] == 0.0 and sc.robot_goal[0] > sc.robot_start[0] + 20
    with pytest.raises(ValueError):
        sc.walls[0, 0, 0] = 1.0  # read-only: a Scenario is a value


def test_facing_matches_the_paper():
    for seed in range(20):
        sc = make_scenario("facing", seed)
        assert 2 * _hall_half_width(sc) == pytest.approx(HALL_WIDTH)
        gap = sc.ped_start[0, 0] - sc.robot_start[0]
        assert gap == pytest.approx(30.0)
        assert abs(sc.robot_start[1]) <= 0.1 and abs(sc.ped_start[0, 1]) <= 0.3
        assert sc.ped_goal[0, 0] < sc.robot_start[0]  # walks toward and past the robot
        assert sc.ped_start_time is None and sc.ped_speed is None


def test_jitter_is_seeded():
    a = make_scenario("facing", np.random.default_rng(5))
    b = make_scenario("facing", np.random.default_rng(5))
    c = make_scenario("facing", np.random.default_rng(6))
    np.testing.assert_array_equal(a.ped_start, b.ped_start)
    np.testing.assert_array_equal(a.robot_start, b.robot_start)
    assert not np.array_equal(a.ped_start, c.ped_start)
    np.testing.assert_array_equal(make_scenario("facing", 5).ped_start, a.ped_start)
    ys = [make_scenario("facing", s).ped_start[0, 1] for s in range(50)]
    assert np.std(ys) > 0.1  # U(-0.3, 0.3) has σ ≈ 0.17


def test_overtaking_pedestrian_is_ahead_slower_and_same_direction():
    for seed in range(10):
        sc = make_scenario("overtaking", seed)
        assert 2 * _hall_half_width(sc) == pytest.approx(HALL_WIDTH)
        assert 4.0 <= sc.ped_start[0, 0] - sc.robot_start[0] <= 5.0
        assert sc.ped_goal[0, 0] > sc.robot_goal[0]
        assert 0.7 <= sc.ped_speed[0] <= 0.9


def test_crossing_pedestrian_crosses_the_robots_path_after_a_delay():
    for seed in range(10):
        sc = make_scenario("crossing", seed)
        assert 2 * _hall_half_width(sc) > HALL_WIDTH  # a wider hall
        y0, y1 = sc.ped_start[0, 1], sc.ped_goal[0, 1]
        assert y0 < sc.robot_start[1] - 2 and y1 > sc.robot_goal[1] + 2
        assert sc.robot_start[0] < sc.ped_start[0, 0] < sc.robot_goal[0]
        assert 4.0 <= sc.ped_start_time[0] <= 6.0


@pytest.mark.parametrize("n", [1, 2, 6, 17, CROWD_MAX])
def test_crowd_places_n_pedestrians_without_overlap_both_directions(n):
    sc = make_scenario("crowd", np.random.default_rng(n), n_peds=n)
    assert sc.n_peds == n
    d = np.hypot(*(sc.ped_start[:, None, :] - sc.ped_start[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    assert d.min() >= 0.6 - 1e-9
    heading = np.sign(sc.ped_goal[:, 0] - sc.ped_start[:, 0])
    assert (heading < 0).sum() == (n + 1) // 2
    assert (heading > 0).sum() == n // 2
    assert np.all(np.abs(sc.ped_start[:, 1]) < _hall_half_width(sc) - 0.25)


def test_crowd_default_size():
    assert make_scenario("crowd", 0).n_peds == 6


def test_unknown_scenario_names_it():
    with pytest.raises(ValueError, match="corridor-of-doom"):
        make_scenario("corridor-of-doom", 0)


@pytest.mark.parametrize("name, n", [("crowd", 0), ("crowd", CROWD_MAX + 1), ("crowd", 2.5),
                                     ("facing", 3)])
def test_bad_n_peds_raises(name, n):
    with pytest.raises(ValueError, match="n_peds"):
        make_scenario(name, 0, n_peds=n)


def test_bad_rng_raises():
    with pytest.raises(ValueError, match="rng"):
        make_scenario("facing", "seven")


def test_scenario_validates_its_fields():
    sc = make_scenario("facing", 0)
    good = {f.name: getattr(sc, f.name) for f in dataclasses.fields(sc)}
    for field, bad in [("walls", np.zeros((2, 3))), ("robot_start", [0.0, 0.0]),
                       ("robot_goal", [1.0, np.nan]), ("ped_goal", np.zeros((2, 2))),
                       ("duration", -1.0), ("goal_radius", 0.0), ("ped_speed", [-1.0]),
                       ("ped_start_time", [-2.0])]:
        with pytest.raises(ValueError, match=field):
            Scenario(**{**good, field: bad})
