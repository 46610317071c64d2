"""Trial protocol: counterbalanced schedules and the trial state machine.

Pure logic, no storage. The study runs every participant through ``repeats``
rounds; each round is one permutation of the variants taken from a Williams
design (a Latin square balanced for first-order carry-over), so across
participants every variant appears equally often at every position and every
ordered pair (a, b) of variants appears equally often as "a directly before b".

Trial lifecycle::

    scheduled --arm--> armed --start--> running --finish--> finished --rate--> rated
        ^                |                 |                   |                 |
        +----disarm------+                 |                   +---invalid-------+--> invalid
                         +------abort------+--> aborted (a replacement is appended)
    armed/running --server restart--> interrupted (a replacement is appended)

``invalid`` keeps the trial with a reason (e.g. a sensor recording problem); the
experimenter may ask for a replacement too.
"""

from __future__ import annotations

import secrets
import string
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum


class TrialState(StrEnum):
    """Where a trial is in its lifecycle (the diagram above); the value is what is stored."""

    SCHEDULED = "scheduled"
    ARMED = "armed"
    RUNNING = "running"
    FINISHED = "finished"
    RATED = "rated"
    ABORTED = "aborted"
    INVALID = "invalid"
    INTERRUPTED = "interrupted"


class EndReason(StrEnum):
    """Why a trial that ran ended (``end_reason``): at the goal, out of time, or stopped; or
    scored from a recording (``pedsafe import-bag``)."""

    GOAL = "goal"
    TIMEOUT = "timeout"
    ABORTED = "aborted"
    IMPORTED = "imported"


STATES = tuple(TrialState)
#: States whose trial has been replaced by a new one appended to the schedule.
REPLACED_STATES = (TrialState.ABORTED, TrialState.INTERRUPTED)
#: States in which a trial occupies the robot.
ACTIVE_STATES = (TrialState.ARMED, TrialState.RUNNING)

# action -> (allowed source states, target state)
TRANSITIONS: dict[str, tuple[tuple[TrialState, ...], TrialState]] = {
    "arm": ((TrialState.SCHEDULED,), TrialState.ARMED),
    "disarm": ((TrialState.ARMED,), TrialState.SCHEDULED),
    "start": ((TrialState.ARMED,), TrialState.RUNNING),
    "finish": ((TrialState.RUNNING,), TrialState.FINISHED),
    "rate": ((TrialState.FINISHED,), TrialState.RATED),
    "abort": ((TrialState.ARMED, TrialState.RUNNING), TrialState.ABORTED),
    "invalid": ((TrialState.FINISHED, TrialState.RATED), TrialState.INVALID),
    "interrupt": ((TrialState.RUNNING,), TrialState.INTERRUPTED),
    # A trial scored from a recording (`pedsafe import-bag`) takes a scheduled slot's place.
    "import": ((TrialState.SCHEDULED,), TrialState.FINISHED),
}


class ProtocolError(Exception):
    """A request that conflicts with the trial's state (HTTP 409); ``str`` is the reason."""


class InvalidInput(ValueError):
    """Input the study's own rules refuse (HTTP 422); ``str`` starts with the field's name.

    A ValueError, so callers that catch those keep working; but only this one is the
    client's fault: any other ValueError reaching the server is a bug (HTTP 500, logged)."""


def transition(state: str, action: str, trial_id: int | None = None) -> TrialState:
    """Target state of ``action`` from ``state``; ProtocolError says why not."""
    if action not in TRANSITIONS:
        raise ValueError(f"action: unknown action {action!r}")
    if state not in STATES:
        raise ValueError(f"state: unknown state {state!r}")
    sources, target = TRANSITIONS[action]
    if state not in sources:
        who = f"trial {trial_id}" if trial_id is not None else "trial"
        allowed = " or ".join(sources)
        raise ProtocolError(f"cannot {action} {who}: it is {state} (must be {allowed})")
    return target


def williams_square(n: int) -> list[list[int]]:
    """Rows of a Williams design for ``n`` treatments (indices 0..n-1).

    Even ``n``: an n x n Latin square whose first row is 0, 1, n-1, 2, n-2, ...
    and row i is that row + i (mod n); every ordered pair of distinct treatments
    is adjacent exactly once. Odd ``n``: those n rows plus their mirror images
    (2n rows), so every ordered pair is adjacent exactly twice.
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n: expected a positive integer, got {n!r}")
    first = [0]
    lo, hi = 1, n - 1
    while len(first) < n:
        first.append(lo)
        lo += 1
        if len(first) < n:
            first.append(hi)
            hi -= 1
    rows = [[(x + i) % n for x in first] for i in range(n)]
    if n % 2 == 1 and n > 1:
        rows += [list(reversed(r)) for r in rows]
    return rows


@dataclass(frozen=True)
class PlannedTrial:
    """One entry of a participant's schedule: ``index`` 1-based order, ``round`` 1-based."""

    index: int
    round: int
    variant: str


def schedule_for(participant_index: int, variants: Sequence[str], repeats: int) -> list[PlannedTrial]:
    """The counterbalanced schedule of the participant registered ``participant_index``-th (0-based).

    Round r (0-based) uses Williams row ``(participant_index + r) mod rows``: the
    first round is the classical assignment (participant p gets row p), so with a
    multiple of ``rows`` participants each round is balanced on its own, and each
    participant also walks through different orders from round to round.
    """
    if isinstance(participant_index, bool) or not isinstance(participant_index, int) \
            or participant_index < 0:
        raise ValueError(f"participant_index: expected an integer >= 0, got {participant_index!r}")
    variants = list(variants)
    if not variants:
        raise ValueError("variants: at least one variant is required")
    if len(set(variants)) != len(variants):
        raise ValueError(f"variants: duplicates in {variants}")
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 1:
        raise ValueError(f"repeats: expected an integer >= 1, got {repeats!r}")
    rows = williams_square(len(variants))
    out: list[PlannedTrial] = []
    for r in range(repeats):
        row = rows[(participant_index + r) % len(rows)]
        for v in row:
            out.append(PlannedTrial(index=len(out) + 1, round=r + 1, variant=variants[v]))
    return out


def assign_codes(variants: Sequence[str], rng: secrets.SystemRandom | None = None) -> dict[str, str]:
    """Blinding codes: letters A, B, C, ... assigned to the variants in random order."""
    variants = list(variants)
    if len(variants) > len(string.ascii_uppercase):
        raise ValueError(f"variants: at most 26 supported, got {len(variants)}")
    rng = rng or secrets.SystemRandom()
    letters = list(string.ascii_uppercase[: len(variants)])
    rng.shuffle(letters)
    return dict(zip(variants, letters))


def counter(trials_by_index: Sequence[tuple[int, bool]], trial_index: int) -> tuple[int, int]:
    """("Trial k of n") for the trial at schedule ``trial_index``.

    ``trials_by_index`` lists (index, replaced) of all the participant's trials,
    ``replaced`` true when a replacement was appended for it (aborted, interrupted,
    or invalid and re-queued). Replaced trials do not count: their replacement
    does, so n stays the planned number of trials. A replaced trial reports the
    position it would have had.
    """
    live = sorted(i for i, replaced in trials_by_index if not replaced)
    n = len(live)
    k = sum(1 for i in live if i <= trial_index)
    if trial_index not in live:
        k += 1
    return max(1, min(k, n)) if n else 0, n


def visible_variant(variant: str | None, blinded: bool) -> str | None:
    """The variant a trial's viewer may see: none while the study is blinded (only its letter
    code). Every page, export, recording and view that names a variant asks here."""
    return None if blinded else variant
