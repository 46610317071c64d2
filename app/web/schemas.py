"""Pydantic models of the HTTP API (the boundary only; inside, plain dicts and dataclasses).

Times are seconds since the Unix epoch (floats); non-finite numbers are sent as
null (JSON has no inf: a ``T_p`` of null with a finished trial means no
pedestrian ever approached).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, JsonValue, StrictFloat, StrictInt, StrictStr, field_validator

from app.common.finite import json_safe
from nav_core.scenarios import SCENARIOS

Rating = Annotated[int, Field(ge=1, le=5, strict=True)]
Gender = Literal["female", "male", "diverse", "undisclosed"]
Experience = Literal["none", "some", "regular"]
# A variant: the paper's four or a study navigator's name (16 characters: the trial column).
VariantName = Annotated[str, Field(min_length=1, max_length=16, pattern=r"^[A-Za-z][A-Za-z0-9_\-]*$")]
NavigatorSpec = Annotated[str, Field(min_length=3, max_length=200,
                                     pattern=r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*:[A-Za-z_][A-Za-z0-9_]*$")]
# Strict: JSON true must not become alpha = 1.0.
ParamValue = StrictFloat | StrictInt | StrictStr | None


def finite(d: dict[str, Any] | None) -> dict[str, Any] | None:
    """A dict of numbers for JSON (app.common.finite)."""
    return json_safe(d)


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")

    @field_validator("*", mode="after")
    @classmethod
    def _no_nul(cls, v: Any) -> Any:
        # PostgreSQL text cannot hold NUL; refuse it up front on every database so a
        # 422 names the field instead of a failed write after the robot has stopped.
        if isinstance(v, str) and "\x00" in v:
            raise ValueError("must not contain NUL characters")
        return v


class LoginIn(Strict):
    password: str = Field(min_length=1, max_length=256)


class LoginOut(BaseModel):
    token: str
    expires_in: float


class StudyIn(Strict):
    """Partial update; omitted fields keep their value. Frozen after the first trial except ``blinded``."""

    # The paper's four or a name from ``navigators`` (checked against the study's settings).
    variants: list[VariantName] | None = Field(None, min_length=1, max_length=8)
    # strict: a JSON 0.0 must not become blinded = false, nor "5" become 5 (found by schemathesis).
    repeats: int | None = Field(None, ge=1, le=50, strict=True)
    params: dict[VariantName, dict[str, ParamValue]] | None = None
    navigators: dict[VariantName, NavigatorSpec] | None = Field(
        None, max_length=4, description="your own navigators: {name: 'package.module:Name'} "
                                        "(nav_core.navigators), each one more variant by its name")
    blinded: bool | None = Field(None, strict=True)
    # The schema lists the scenarios (nav_core.scenarios); the check stays validate_settings'.
    scenario: str | None = Field(None, min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_\-]+$",
                                 json_schema_extra={"enum": list[JsonValue](sorted(SCENARIOS))})
    timeout_s: float | None = Field(None, gt=0, le=600, strict=True)
    goal_radius: float | None = Field(None, gt=0, le=5, strict=True)


class StudyOut(BaseModel):
    variants: list[str]
    repeats: int
    params: dict[str, dict[str, Any]]
    blinded: bool
    scenario: str
    timeout_s: float
    goal_radius: float
    navigators: dict[str, str] = Field(default_factory=dict, description="the study's own navigators")
    codes: dict[str, str] | None = Field(description="variant -> letter; null while blinded")
    letters: list[str]
    frozen: bool
    simulated: bool
    participants: int
    trials_per_participant: int


class ParticipantIn(Strict):
    code: str = Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_\-]+$",
                      description="pseudonymous code, e.g. P07 (no names)")
    age: int = Field(ge=18, le=120, strict=True, description="adults only (consent)")
    gender: Gender
    experience: Experience = Field(description="prior experience with robots")
    trust: int = Field(ge=1, le=5, strict=True, description="trust in robots, 1-5")
    # The schema says true only (a false consent is refused, so it is no valid input).
    consent: bool = Field(strict=True, json_schema_extra={"const": True})

    @field_validator("consent")
    @classmethod
    def _consent_given(cls, v: bool) -> bool:
        if v is not True:
            raise ValueError("the participant's consent must be confirmed")
        return v


class ParticipantOut(BaseModel):
    id: int
    index: int
    code: str
    age: int
    gender: str
    experience: str
    trust: int
    consent: bool
    simulated: bool
    created_at: float
    survey_token: str
    survey_url: str
    done: int = Field(description="trials finished or rated")
    total: int = Field(description="planned trials (n of 'Trial k of n')")
    next_trial_id: int | None
    withdrawn: bool = Field(False, description="withdrawn: kept in the audit log, out of the statistics")


class ScheduleItem(BaseModel):
    trial_id: int
    index: int
    round: int
    k: int
    n: int
    variant_code: str
    variant: str | None = Field(description="null while blinded")
    state: str
    requeued_from: int | None


class ParticipantCreated(BaseModel):
    participant: ParticipantOut
    schedule: list[ScheduleItem]
    survey_token: str
    survey_url: str


class ParticipantDetail(BaseModel):
    participant: ParticipantOut
    schedule: list[ScheduleItem]


class TrialOut(BaseModel):
    id: int
    participant_id: int
    participant_code: str
    index: int
    round: int
    k: int
    n: int
    variant_code: str
    variant: str | None = Field(description="null while blinded")
    state: str
    reason: str | None
    end_reason: str | None = Field(description="goal | timeout | aborted")
    requeued_from: int | None
    replaced_by: int | None
    armed_at: float | None
    started_at: float | None
    ended_at: float | None
    metrics: dict[str, Any] | None
    metrics_error: str | None
    ratings: dict[str, int] | None
    has_series: bool
    has_recording: bool = False
    simulated: bool
    live: dict[str, Any] | None = Field(description="control-loop view while armed/running")
    storage_error: str | None = Field(None, description="the trial ended but storage failed: what is "
                                                        "not saved yet (retried until it is)")


class StartOut(BaseModel):
    trial: TrialOut
    countdown_s: float = Field(description="wall seconds until the trial runs (3-2-1 scaled by time_scale)")


class AbortIn(Strict):
    reason: str = Field("aborted by the experimenter", min_length=1, max_length=500)


class WithdrawIn(Strict):
    reason: str = Field("the participant withdrew", min_length=1, max_length=500)


class InvalidIn(Strict):
    reason: str = Field(min_length=1, max_length=500)
    requeue: bool = Field(False, strict=True)


class SurveyIn(Strict):
    comfort: Rating
    smoothness: Rating
    distance: Rating
    speed: Rating


class SurveyTrial(BaseModel):
    id: int
    k: int
    n: int


class SurveyCurrent(BaseModel):
    """What the participant's page may know: the counter and the trial awaiting a rating."""

    participant_code: str
    status: Literal["rate", "wait", "done"]
    trial: SurveyTrial | None
    rated: int
    total: int


class SurveyDone(BaseModel):
    ok: bool
    trial_id: int
    k: int
    n: int


class EstopOut(BaseModel):
    estop: bool
    aborted_trial: int | None = None
    saved: bool = Field(True, description="false: the E-STOP holds but storage failed; it is saved "
                                          "(and the trial aborted in the store) once storage recovers")
    detail: str | None = Field(None, description="what was not saved, and why")


class EstopInfo(BaseModel):
    estop: bool
    direct_port: int | None = Field(None, description="the E-STOP's own listener (POST /api/estop there "
                                                      "too, on this host); null without one")


class HealthOut(BaseModel):
    ok: bool
    mode: str
    estop: bool
    estop_reason: str | None
    link: dict[str, Any]
    loop: dict[str, Any]
    loop_alive: bool
    time_scale: float
    simulated: bool
    trial: dict[str, Any] | None
