"""The control loop and the lab use what a link declares (robot_link.base's capability
Protocols), and the E-STOP's source travels as a value, not as a string parsed back."""

from __future__ import annotations

from app.control.link_status import link_latency, link_realtime, link_stats
from app.control.loop import ControlLoop, estop_reason
from app.lab.trial_world import arm_goal, goal_mode
from robot_link.base import (
    Configured,
    Diagnostics,
    EstopSource,
    LatchingEstop,
    PedestrianGate,
    RealtimeThreads,
    ResettableWorld,
    SettableGoal,
    SimulatedFlag,
)
from robot_link.sim_link import SimLink
from tests.app.app_fake_robot import FakeLink


def test_the_simulator_declares_its_latch_its_reset_its_pedestrian_gate_and_its_realtime_path_only():
    link = SimLink("facing", seed=0, autostart=False)
    try:
        assert isinstance(link, LatchingEstop) and isinstance(link, ResettableWorld)
        assert isinstance(link, PedestrianGate) and isinstance(link, RealtimeThreads)
        for absent in (SettableGoal, SimulatedFlag, Configured, Diagnostics):
            assert not isinstance(link, absent), absent
        # What the lab derives from that: no goal to place, no diagnostics to show, and a
        # real-time path that is off unless asked for (serve --realtime).
        assert goal_mode(link) == "odom" and arm_goal(link, "facing") is None
        assert link_stats(link) is None and link_latency(link) is None
        assert link_realtime(link) == {"priority": 0, "threads": [], "refused": None}
    finally:
        link.close()


class LatchingFake(FakeLink):
    """FakeLink plus a latch of its own that records what it was told."""

    def __init__(self) -> None:
        super().__init__()
        self.latched: list[str] = []

    def estop(self, reason: str = "console") -> None:
        self.latched.append(reason)

    def clear_estop(self) -> bool:
        self.latched.append("cleared")
        return True


def test_the_link_hears_the_estop_source_and_the_trial_reason_is_worded_from_it():
    link = LatchingFake()
    loop = ControlLoop(link, [])
    assert isinstance(link, LatchingEstop) and not isinstance(FakeLink(), LatchingEstop)
    loop.estop(EstopSource.RESTART)
    assert link.latched == ["latched before restart"]  # the source itself, not "E-STOP (...)"
    assert loop.status()["estop_reason"] == "E-STOP (latched before restart)"
    assert estop_reason(EstopSource.CONSOLE) == "E-STOP (console)"
    assert loop.clear_estop() and link.latched[-1] == "cleared"


def test_a_link_without_a_latch_still_stops_on_estop():
    link = FakeLink()
    loop = ControlLoop(link, [])
    stops = link.stops
    loop.estop(EstopSource.CONSOLE)
    assert link.stops == stops + 1 and loop.estop_latched
