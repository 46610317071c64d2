"""What one control tick produced, and the sink interface that consumes it.

The control loop (app/control/loop.py) builds one ``TickRecord`` per 50 Hz tick and hands it
to every registered ``TickSink`` (WebSocket telemetry, viser view, rerun recorder,
trial time-series writer). Sinks must return at once: anything slow is queued and
done on the sink's own thread, dropped when behind, so the loop never waits.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Protocol

from nav_core.navigator import NavOutput
from robot_link.base import Health, Observation


class LoopMode(StrEnum):
    """What the control loop did in a tick (app/control/loop.py's module docstring)."""

    IDLE = "idle"  # zero command (nothing armed, or armed / counting down)
    TRIAL = "trial"  # the navigator drove
    TELEOP = "teleop"  # the deadman was held: the teleop command
    STOPPED = "stopped"  # E-STOP or a link fault: zero command


@dataclass(frozen=True)
class TickRecord:
    """One control tick.

    ``t`` trial time [s] (monotonic, 0 at trial start; loop time when idle);
    ``obs`` what the link reported; ``nav`` the navigator's full output (None when
    the navigator did not run: idle, teleop, stopped); ``v_cmd`` [m/s] and
    ``omega_cmd`` [rad/s] the command actually sent; ``mode`` a ``LoopMode``
    ("idle" | "trial" | "teleop" | "stopped"); ``compute_s`` [s] time spent in the
    tick; ``period_s`` [s] time since the previous tick started.
    """

    t: float
    obs: Observation
    nav: NavOutput | None
    v_cmd: float
    omega_cmd: float
    mode: str  # a LoopMode (a str: replayed recordings carry the plain value)
    health: Health
    compute_s: float
    period_s: float
    trial_id: int | None = None


@dataclass(frozen=True)
class TrialInfo:
    """Metadata of a trial as the sinks may see it.

    ``variant`` is None while the study is blinded and the trial is not finished,
    so nothing downstream can leak it.
    """

    trial_id: int
    participant_code: str
    variant_code: str
    variant: str | None
    params: dict[str, Any] = field(default_factory=dict)
    simulated: bool = True
    # What a person reads: participant and "k of n" ("P01 trial 3 of 20"); trial_id is for machines.
    label: str = ""

    @property
    def title(self) -> str:
        return self.label or f"Trial {self.trial_id}"


class TickSink(Protocol):
    def on_trial_start(self, info: TrialInfo) -> None: ...

    def on_tick(self, record: TickRecord) -> None: ...

    def on_trial_end(self, info: TrialInfo, state: str, reason: str | None) -> None: ...
