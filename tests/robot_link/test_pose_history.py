"""Odometry history: pose interpolated at a frame's header stamp, stamp mapped to monotonic."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot_link.perception.pose_history import ClockMap, PoseHistory


def test_empty_history_gives_none():
    assert PoseHistory().at(1.0, 2.0) is None and PoseHistory().latest() is None


def test_interpolates_position_and_heading_between_samples():
    h = PoseHistory()
    h.add(100.00, 5.010, 0.0, 0.0, 0.0)
    h.add(100.02, 5.031, 0.2, -0.1, 0.4)
    pose, stamp = h.at(100.005, 5.2)
    np.testing.assert_allclose(pose, [0.05, -0.025, 0.1], atol=1e-12)
    # offset = min(arrival - header) = 5.010 - 100.00 -> stamp on the monotonic clock
    assert stamp == pytest.approx(100.005 + (5.010 - 100.00), abs=1e-9)


def test_heading_interpolates_across_pi():
    h = PoseHistory()
    h.add(0.0, 0.0, 0.0, 0.0, 3.0)
    h.add(1.0, 1.0, 0.0, 0.0, -3.0)  # turned +0.283 rad through π, not -6 rad
    pose, _ = h.at(0.5, 1.0)
    assert abs(pose[2]) == pytest.approx(math.pi, abs=1e-12)
    pose, _ = h.at(0.25, 1.0)
    assert pose[2] == pytest.approx(3.0 + 0.25 * (2 * math.pi - 6.0), abs=1e-12)


def test_stamp_never_later_than_arrival_and_clamped_outside_the_samples():
    h = PoseHistory(tolerance=0.25)
    h.add(10.0, 1.0, 1.0, 2.0, 0.1)
    h.add(10.1, 1.1, 2.0, 2.0, 0.1)
    pose, stamp = h.at(10.2, 1.15)  # newer than the last odometry: latest pose
    np.testing.assert_allclose(pose, [2.0, 2.0, 0.1])
    assert stamp == pytest.approx(1.15)  # header+offset = 1.2 would be after the arrival
    pose, stamp = h.at(9.9, 1.3)  # a little older than the history: first pose
    np.testing.assert_allclose(pose, [1.0, 2.0, 0.1])
    assert stamp == pytest.approx(0.9)


def test_header_off_the_odometry_timeline_falls_back_to_arrival():
    h = PoseHistory(tolerance=0.25)
    h.add(10.0, 1.0, 1.0, 2.0, 0.1)
    h.add(10.1, 1.1, 3.0, 2.0, 0.1)
    for header in (0.0, 50.0, math.nan):  # another clock, or garbage
        pose, stamp = h.at(header, 1.7)
        np.testing.assert_allclose(pose, [3.0, 2.0, 0.1])
        assert stamp == 1.7


def test_window_and_clock_jump():
    h = PoseHistory(window=1.0)
    for k in range(30):
        h.add(k * 0.1, 50 + k * 0.1, float(k), 0.0, 0.0)
    assert h.at(0.5, 60.0)[1] == 60.0  # pruned: older than the window
    h.add(1.0, 60.0, 99.0, 0.0, 0.0)  # robot restarted: its clock went back
    np.testing.assert_allclose(h.latest(), [99.0, 0.0, 0.0])
    assert h.at(2.0, 60.1)[1] == 60.1


@pytest.mark.parametrize("seed", range(5))
def test_clock_map_offset_is_the_minimum_over_the_window(seed):
    """Against a brute-force minimum of arrival - header over the last ``window`` seconds
    of arrivals (monotonic, as this machine's clock): random transport delays, dropouts,
    and restarts (the robot's clock jumping back, with a new offset) that clear it."""
    rng = np.random.default_rng(seed)
    clock = ClockMap(window=2.0, tolerance=0.25)
    seen: list[tuple[float, float]] = []  # (arrival, arrival - header) since the last restart
    header, offset, arrival = 0.0, 50.0, -math.inf
    for _ in range(1500):
        if rng.random() < 0.003 and header > 1.0:
            header, offset = 0.0, offset + 7.0
            seen.clear()
        else:
            header += 0.02 if rng.random() < 0.95 else rng.uniform(0.1, 1.0)
        arrival = max(arrival + 1e-6, header + offset + rng.exponential(0.005))
        clock.add(header, arrival)
        seen.append((arrival, arrival - header))
        smallest = min(o for a, o in seen if a >= arrival - 2.0)
        probe = header + 0.01
        assert clock.to_local(probe, math.inf) == pytest.approx(probe + smallest, abs=1e-9)
        assert clock.to_local(probe, arrival) == min(probe + smallest, arrival)
