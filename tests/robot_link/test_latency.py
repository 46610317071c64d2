"""LatencyWindow: which commands count, and the robot's clock mapped onto ours."""

from __future__ import annotations

import numpy as np
import pytest

from robot_link.zenoh.latency import LatencyWindow

OFFSET = 1.7e9  # the robot stamps epoch time; arrivals are monotonic (float resolution ~0.2 µs)


def test_only_commands_computed_from_an_observation_count():
    w = LatencyWindow()
    w.commanded(5.0)  # a watchdog's zero before anything was observed
    assert w.summary() == {"latency_n": 0}
    w.odom(OFFSET + 10.0, 10.001)  # 1 ms transport
    w.observed(OFFSET + 10.0, 10.001)
    w.commanded(10.004)
    w.commanded(10.010)  # a second command from the same observation (a cancel): not counted
    s = w.summary()
    assert s["latency_n"] == 1
    # The smallest transport seen so far is this sample's own: sample time = its arrival.
    assert s["sample_to_cmd_p50_ms"] == pytest.approx(3.0, abs=1e-3)
    assert s["arrival_to_cmd_p50_ms"] == pytest.approx(3.0, abs=1e-3)


def test_the_sample_time_is_the_header_plus_the_smallest_offset_seen():
    w = LatencyWindow()
    rng = np.random.default_rng(0)
    delays = 0.0005 + rng.exponential(0.002, 100)  # transport 0.5 ms + queueing
    for k, d in enumerate(delays):
        t = 100.0 + 0.02 * k
        w.odom(OFFSET + t, t + d)
    t = 100.0 + 0.02 * 99
    w.observed(OFFSET + t, t + delays[-1])
    w.commanded(t + delays[-1] + 0.002)
    s = w.summary()
    assert s["arrival_to_cmd_p50_ms"] == pytest.approx(2.0, abs=1e-3)
    # Only the smallest delay is not seen: sample -> command = this sample's delay above it + 2 ms.
    assert s["sample_to_cmd_p50_ms"] == pytest.approx((delays[-1] - delays.min()) * 1e3 + 2.0, abs=1e-3)
    # The raw lag with the clocks' offset added back is the whole latency, smallest delay included.
    lags = w.stamp_lags()
    assert lags.shape == (1,) and lags[0] + OFFSET == pytest.approx(delays[-1] + 0.002, abs=1e-6)


def test_a_robot_clock_jumping_back_restarts_the_mapping():
    w = LatencyWindow()
    for k in range(10):
        w.odom(OFFSET + 50.0 + 0.02 * k, 50.0 + 0.02 * k + 0.001)
    # The base restarted: its clock reads 30 s earlier; without a restart the old offset
    # would put this sample 30 s in the past.
    w.odom(OFFSET + 20.3, 50.3 + 0.001)
    w.observed(OFFSET + 20.3, 50.301)
    w.commanded(50.303)
    assert w.summary()["sample_to_cmd_p99_ms"] == pytest.approx(2.0, abs=1e-3)


def test_percentiles_over_the_last_window_commands():
    w = LatencyWindow(window=50)
    lat = np.linspace(0.001, 0.010, 80)
    for k, x in enumerate(lat):
        t = float(k)
        w.odom(OFFSET + t, t)
        w.observed(OFFSET + t, t)
        w.commanded(t + x)
    s = w.summary()
    assert s["latency_n"] == 50
    np.testing.assert_allclose(w.stamp_lags() + OFFSET, lat[-50:], atol=1e-6)  # oldest first
    assert s["arrival_to_cmd_p99_ms"] == pytest.approx(np.percentile(lat[-50:], 99) * 1e3)
    assert s["sample_to_cmd_p50_ms"] == pytest.approx(np.median(lat[-50:]) * 1e3)


def test_since_leaves_out_the_commands_published_before_it():
    w = LatencyWindow()
    lat = np.r_[np.full(20, 0.030), np.linspace(0.001, 0.003, 30)]  # a slow warm-up, then steady
    for k, x in enumerate(lat):
        t = float(k)
        w.odom(OFFSET + t, t)
        w.observed(OFFSET + t, t)
        w.commanded(t + x)
    s = w.summary(since=20.0)  # command k is published at k + lat[k]: the first 20 before 20 s
    assert s["latency_n"] == 30
    assert s["sample_to_cmd_p99_ms"] == pytest.approx(np.percentile(lat[20:], 99) * 1e3)
    assert w.summary()["sample_to_cmd_p99_ms"] == pytest.approx(30.0, abs=1e-3)  # all 50
    assert w.summary(since=100.0) == {"latency_n": 0}
