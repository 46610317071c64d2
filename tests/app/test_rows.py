"""The store's records (app/store/rows.py) and the response models that read them."""

from __future__ import annotations

import dataclasses

import pytest
from pydantic import ValidationError

from app.store.repository import Store
from app.store.rows import ParticipantRow, TrialRow
from app.study.protocol import EndReason, TrialState
from app.web.schemas import ScheduleItem, TrialOut
from tests.app.test_store import PERSON


@pytest.fixture
def store(tmp_path):
    s = Store.open(tmp_path / "data", url=f"sqlite:///{tmp_path / 'data' / 'pedsafe.db'}")
    yield s
    s.close()


def test_the_store_hands_out_frozen_records_with_typed_states(store):
    p = store.add_participant(PERSON)
    assert isinstance(p, ParticipantRow) and (p.code, p.age, p.consent) == ("P01", 30, True)
    t = store.trials(p.id)[0]
    assert isinstance(t, TrialRow) and t.state is TrialState.SCHEDULED and t.end_reason is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        t.state = TrialState.ARMED
    store.transition(t.id, "arm")
    store.transition(t.id, "start")
    ended = store.transition(t.id, "abort", end_reason="aborted", reason="pedestrian stumbled")
    assert ended.state is TrialState.ABORTED and ended.end_reason is EndReason.ABORTED
    assert t.state is TrialState.SCHEDULED  # the copy read before is what it was
    assert (ended.k, ended.n) == (1, 20) and ended.replaced_by is not None
    assert ended.label == "P01 trial 1 of 20"  # how the messages name it


def test_a_response_model_reads_the_record_by_name_and_the_computed_fields_win(store):
    p = store.add_participant(PERSON)
    t = store.trials(p.id)[0]
    out = TrialOut.from_row(t, variant=None, has_recording=True)
    assert (out.id, out.participant_code, out.k, out.n, out.variant_code) == \
        (t.id, "P01", 1, 20, t.variant_code)
    assert out.variant is None and t.variant  # hidden by the caller, not by the record
    assert out.state == "scheduled" and type(out.state) is str  # JSON carries the plain value
    assert out.has_series is False and out.has_recording is True and out.live is None
    item = ScheduleItem.from_row(t, trial_id=t.id, variant=t.variant)
    assert (item.trial_id, item.index, item.variant) == (t.id, 1, t.variant)
    with pytest.raises(ValidationError, match="trial_id"):  # a missing field is named
        ScheduleItem.from_row(t, variant=None)
    with pytest.raises(ValidationError, match="has_recording"):  # computed values are validated too
        TrialOut.from_row(t, variant=None, has_recording="maybe")
