"""What the store hands out: one frozen record per trial and per participant.

``Store`` (app/store/repository.py) never lets an ORM object or its session out; it copies
each row into one of these, with what it joins in (the participant's code, the variant's
letter code, "Trial k of n", the ratings). Frozen, so a reader cannot change what another
reader sees; a changed copy is ``dataclasses.replace(row, ...)``. The API's response models
(app/web/schemas.py) read their fields from these by name, so a field is named once on
each side of the HTTP edge.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from app.study.protocol import EndReason, TrialState


@dataclass(frozen=True)
class ParticipantRow:
    """One participant as registered (pseudonymous ``code``, no names). ``index`` is the
    0-based order of registration (their Williams row); ``seed`` fixes their pedestrian's
    traits; ``survey_token`` opens their rating page; times are Unix epoch seconds."""

    id: int
    index: int
    code: str
    age: int
    gender: str
    experience: str
    trust: int
    consent: bool
    survey_token: str
    seed: int
    simulated: bool
    created_at: float


@dataclass(frozen=True)
class TrialRow:
    """One planned, run or re-queued trial.

    ``index`` is the 1-based place in the participant's schedule, ``round`` the 1-based
    round; ``k`` of ``n`` is the counter the participant sees ("Trial k of n": replaced
    trials do not count). ``metrics`` holds the paper's measures (T_p [s], v_vic [m/s],
    D_min [m], ...; non-finite floats as floats), ``ratings`` the four 1-5 items or None.
    Times are Unix epoch seconds. ``series_path`` is relative to the data folder.

    ``live`` (the control loop's view while armed or running) and ``storage_error`` (what
    of the trial's end is not saved yet) are never stored: the Lab adds them
    (``dataclasses.replace``) when it answers for a trial.
    """

    id: int
    participant_id: int
    participant_code: str
    index: int
    round: int
    k: int
    n: int
    variant: str
    variant_code: str
    state: TrialState
    seed: int
    reason: str | None
    end_reason: EndReason | None
    requeued_from: int | None
    replaced_by: int | None
    params: dict[str, Any] | None
    metrics: dict[str, Any] | None
    metrics_error: str | None
    ratings: dict[str, int] | None
    series_path: str | None
    file_stem: str
    created_at: float
    armed_at: float | None
    started_at: float | None
    ended_at: float | None
    simulated: bool
    live: dict[str, Any] | None = None
    storage_error: str | None = None

    @property
    def label(self) -> str:
        """The trial as a person reads it: participant and "k of n" ("P01 trial 3 of 20");
        database ids are for machines."""
        return f"{self.participant_code} trial {self.k} of {self.n}"

    @property
    def has_series(self) -> bool:
        """Whether the trial's 50 Hz series was saved to a file."""
        return bool(self.series_path)
