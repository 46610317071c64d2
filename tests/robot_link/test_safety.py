"""Safety logic with explicit times: watchdogs, E-STOP latch, clamping, deadman."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from robot_link.safety import Deadman, Limits, SafetyConfig, Watchdog, clamp_command

LIM = Limits(v_max=3.0, v_min=-1.0, omega_max=2.52, teleop_v_max=0.8, teleop_omega_max=1.0)
SOURCES = ("zed_left", "zed_right", "lidar")


def fresh(now=10.0) -> Watchdog:
    w = Watchdog(SafetyConfig(), perception_sources=SOURCES)
    w.odom_received(now)
    for s in SOURCES:
        w.perception_received(s, now)
    return w


def test_all_fresh_is_ok_and_ages_are_measured():
    w = fresh(10.0)
    s = w.state(10.15)
    assert s.ok and s.reasons == () and not s.estop and s.link_up
    assert s.odom_age == pytest.approx(0.15) and s.perception_age == pytest.approx(0.15)


def test_nothing_received_yet_is_not_ok():
    s = Watchdog(SafetyConfig(), SOURCES).state(0.0)
    assert not s.ok and math.isinf(s.odom_age) and math.isinf(s.perception_age)
    assert "no odometry" in s.reasons and "no zed_left" in s.reasons


def test_stale_odometry_threshold_is_200_ms():
    w = fresh(10.0)
    for s in SOURCES:
        w.perception_received(s, 10.25)
    assert w.state(10.199).ok
    s = w.state(10.201)
    assert not s.ok and s.reasons == ("stale odometry (201 ms)",)


def test_stale_perception_uses_the_oldest_source():
    w = fresh(10.0)
    w.odom_received(10.3)
    w.perception_received("zed_left", 10.3)
    w.perception_received("lidar", 10.3)
    assert w.state(10.299).ok  # zed_right just under 300 ms old
    s = w.state(10.31)
    assert not s.ok and s.perception_age == pytest.approx(0.31)
    assert s.reasons == ("stale zed_right (310 ms)",)


def test_unknown_perception_source_is_an_error():
    with pytest.raises(ValueError, match="zed_front"):
        fresh().perception_received("zed_front", 1.0)


def test_link_down_stops():
    w = fresh()
    w.set_link_up(False)
    s = w.state(10.0)
    assert not s.ok and not s.link_up and "link down" in s.reasons
    w.set_link_up(True)
    assert w.state(10.0).ok


def test_base_estop_is_latched_until_cleared_and_clear_refused_while_active():
    w = fresh()
    w.base_status(1)
    s = w.state(10.0)
    assert not s.ok and s.estop and "base e-stop" in s.estop_reason
    assert not w.clear_estop()  # base still reports it
    w.base_status(0)
    assert w.state(10.0).estop  # latched after the base released it
    assert w.clear_estop()
    assert w.state(10.0).ok


def test_console_estop_latches_and_clears():
    w = fresh()
    w.estop("console")
    w.estop("second press")
    s = w.state(10.0)
    assert s.estop and s.estop_reason == "e-stop (console)" and not s.ok
    assert w.clear_estop() and w.state(10.0).ok


def test_base_exception_is_a_fault_but_not_latched():
    w = fresh()
    w.base_status(2)
    s = w.state(10.0)
    assert not s.ok and not s.estop and any("exception" in r for r in s.reasons)
    w.base_status(0)
    assert w.state(10.0).ok


def test_faults_set_and_clear():
    w = fresh()
    w.set_fault("perception", "perception error (boom)")
    assert w.state(10.0).reasons == ("perception error (boom)",)
    w.set_fault("perception", None)
    assert w.state(10.0).ok


def test_gate_zeroes_when_not_ok_and_clamps_when_ok():
    w = fresh(10.0)
    assert w.gate(5.0, -9.0, LIM, 10.1) == (3.0, -2.52)
    assert w.gate(0.5, 0.2, LIM, 10.1) == (0.5, 0.2)
    assert w.gate(0.5, 0.2, LIM, 10.5) == (0.0, 0.0)  # stale everything
    w2 = fresh(10.0)
    w2.estop()
    assert w2.gate(0.5, 0.2, LIM, 10.0) == (0.0, 0.0)


@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True, allow_infinity=True),
       st.booleans())
def test_clamp_always_within_limits(v, w, teleop):
    cv, cw = clamp_command(v, w, LIM, teleop=teleop)
    vmax, wmax = (0.8, 1.0) if teleop else (3.0, 2.52)
    vmin = -0.8 if teleop else -1.0
    assert vmin <= cv <= vmax and -wmax <= cw <= wmax
    if not math.isfinite(v):
        assert cv == 0.0
    elif vmin <= v <= vmax:
        assert cv == v
    else:
        assert cv == (vmax if v > 0 else vmin)
    if not math.isfinite(w):
        assert cw == 0.0
    elif abs(w) <= wmax:
        assert cw == w


def test_teleop_limits_never_exceed_hard_limits():
    tight = Limits(v_max=0.5, v_min=-0.2, omega_max=0.5, teleop_v_max=1.0, teleop_omega_max=2.0)
    assert clamp_command(9, 9, tight, teleop=True) == (0.5, 0.5)
    assert clamp_command(-9, -9, tight, teleop=True) == (-0.2, -0.5)


def test_deadman_must_be_reasserted():
    d = Deadman(timeout=0.3)
    assert not d.held(0.0) and d.filter(0.5, 0.5, LIM, 0.0) == (0.0, 0.0)
    d.hold(1.0)
    assert d.held(1.0) and d.held(1.29) and not d.held(1.31)
    assert d.filter(5.0, -5.0, LIM, 1.1) == (0.8, -1.0)  # teleop limits
    d.hold(1.2)
    assert not d.held(1.1)  # a hold stamped later than "now" does not count
    d.release()
    assert not d.held(1.2)


def test_default_limits_come_from_params():
    from nav_core.params import Params

    p = Params()
    assert Limits().v_max == p.v_limit and Limits().omega_max == p.omega_limit


@pytest.mark.parametrize("kwargs, field", [
    ({"v_max": -1.0}, "limits.v_max"), ({"v_min": 0.5}, "limits.v_min"), ({"omega_max": math.nan}, "omega_max"),
])
def test_bad_limits_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Limits(**kwargs)


@pytest.mark.parametrize("name", ["odom_timeout", "perception_timeout", "heartbeat_hz", "command_timeout"])
def test_bad_safety_config_names_the_field(name):
    with pytest.raises(ValueError, match=f"safety.{name}"):
        SafetyConfig(**{name: 0.0})
    with pytest.raises(ValueError, match="deadman_timeout"):
        Deadman(timeout=-1)


def test_default_timeouts_stop_a_dead_console_within_200_ms():
    from robot_link.config import load_config

    cfg = SafetyConfig()
    assert cfg.command_timeout <= 0.18 and cfg.command_timeout + 1.0 / cfg.heartbeat_hz <= 0.2
    assert cfg.deadman_timeout == 0.15 and Deadman().timeout == 0.15
    packaged = load_config().safety  # robot.toml says the same as the defaults
    assert (packaged.command_timeout, packaged.deadman_timeout, packaged.heartbeat_hz) == \
        (cfg.command_timeout, cfg.deadman_timeout, cfg.heartbeat_hz)
    d = Deadman()
    d.hold(1.0)
    assert d.held(1.149) and not d.held(1.151)


def test_next_stale_is_the_earliest_threshold_still_ahead():
    w = Watchdog(SafetyConfig(odom_timeout=0.2, perception_timeout=0.3), perception_sources=("lidar", "zed"))
    assert w.next_stale(0.0) == math.inf  # nothing seen: nothing can turn stale
    w.odom_received(1.0)
    w.perception_received("lidar", 0.95)
    assert w.next_stale(1.0) == pytest.approx(1.2)  # odometry first
    w.perception_received("zed", 0.85)
    assert w.next_stale(1.0) == pytest.approx(1.15)  # zed at 0.85 + 0.3
    assert w.next_stale(1.16) == pytest.approx(1.2)  # zed is stale already: the next one
    assert w.next_stale(1.3) == math.inf
