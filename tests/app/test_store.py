"""The study database on a real SQLite file."""

from __future__ import annotations

import math
import sqlite3

import pytest

from app.store.repository import NotFound, Store
from app.study.protocol import ProtocolError

PERSON = dict(code="P01", age=30, gender="female", experience="none", trust=4, consent=True)


@pytest.fixture
def store(tmp_path):
    s = Store.open(tmp_path / "data", url=f"sqlite:///{tmp_path / 'data' / 'pedsafe.db'}")
    yield s
    s.close()


def test_sqlite_runs_in_wal_with_full_sync(store, tmp_path):
    with store.engine.connect() as c:
        assert c.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert c.exec_driver_sql("PRAGMA synchronous").scalar() == 2  # FULL
    assert (tmp_path / "data" / "trials").is_dir()


def test_default_study_is_table_one_with_four_variants(store):
    st = store.study()
    assert st["settings"]["variants"] == ["SFM", "TSFM", "PSFM", "PTSFM"]
    assert st["settings"]["repeats"] == 5 and st["settings"]["blinded"] is True
    assert st["settings"]["params"]["SFM"]["t_h"] == 0.0
    assert st["settings"]["params"]["PTSFM"]["t_h"] == 2.0
    assert st["settings"]["params"]["TSFM"]["alpha"] == 183.5
    assert st["settings"]["params"]["SFM"]["force_cap"] is None
    assert sorted(st["codes"].values()) == ["A", "B", "C", "D"]
    assert st["frozen"] is False


def test_participant_gets_a_counterbalanced_schedule(store):
    p0 = store.add_participant(PERSON)
    p1 = store.add_participant({**PERSON, "code": "P02"})
    t0 = store.trials(p0.id)
    t1 = store.trials(p1.id)
    assert len(t0) == len(t1) == 20
    assert [t.state for t in t0] == ["scheduled"] * 20
    assert [t.index for t in t0] == list(range(1, 21))
    assert (t0[0].k, t0[0].n) == (1, 20)
    first0 = [t.variant for t in t0[:4]]
    first1 = [t.variant for t in t1[:4]]
    assert first0 != first1 and sorted(first0) == sorted(first1)
    assert p0.survey_token != p1.survey_token
    assert store.participant_by_token(p1.survey_token).code == "P02"
    assert store.participant_by_token("nope") is None


def test_schedule_does_not_reveal_which_variant_a_letter_codes(tmp_path):
    # The letter pattern of a schedule is public (Williams rows); the variants behind
    # the letters must differ from study to study, or one schedule decodes them all.
    orders, patterns = set(), set()
    for k in range(6):
        st = Store.open(tmp_path / f"s{k}", url=f"sqlite:///{tmp_path / f's{k}.db'}")
        try:
            trials = st.trials(st.add_participant(PERSON).id)[:4]
            orders.add(tuple(t.variant for t in trials))
            patterns.add(tuple(t.variant_code for t in trials))
        finally:
            st.close()
    assert patterns == {("A", "B", "D", "C")}
    assert len(orders) > 1  # all six alike by chance: (1/24)^5


def test_invalid_and_requeued_trial_does_not_grow_the_counter(store):
    pid = store.add_participant(PERSON).id
    first = store.trials(pid)[0].id
    for action in ("arm", "start", "finish"):
        store.transition(first, action)
    store.transition(first, "invalid", requeue=True, reason="lidar recording lost")
    trials = store.trials(pid)
    assert len(trials) == 21
    assert {t.n for t in trials} == {20}
    assert (trials[-1].k, trials[-1].n) == (20, 20)


def test_participant_validation(store):
    store.add_participant(PERSON)
    with pytest.raises(ProtocolError, match="already exists"):
        store.add_participant(PERSON)
    with pytest.raises(ValueError, match="consent"):
        store.add_participant({**PERSON, "code": "P09", "consent": False})
    with pytest.raises(NotFound):
        store.participant(999)
    with pytest.raises(NotFound):
        store.trial(999)


def test_lifecycle_requeue_rating_and_freeze(store):
    p = store.add_participant(PERSON)
    trials = store.trials(p.id)
    tid = trials[0].id
    store.transition(tid, "arm", armed_at=1.0)
    assert store.study()["frozen"] is True
    with pytest.raises(ProtocolError, match="frozen"):
        store.update_study({"repeats": 2})
    assert store.update_study({"blinded": False})["settings"]["blinded"] is False
    store.transition(tid, "start", started_at=2.0)
    t = store.transition(tid, "abort", reason="pedestrian stumbled")
    assert t.state == "aborted" and t.reason == "pedestrian stumbled"
    after = store.trials(p.id)
    assert len(after) == 21
    repl = after[-1]
    assert repl.index == 21 and repl.variant == trials[0].variant
    assert repl.requeued_from == tid and t.replaced_by == repl.id
    assert repl.state == "scheduled"
    assert store.next_trial(p.id).id == trials[1].id
    assert (repl.k, repl.n) == (20, 20)

    t2 = trials[1].id
    for a in ("arm", "start"):
        store.transition(t2, a)
    with pytest.raises(ProtocolError, match="cannot rate"):
        store.rate(t2, dict(comfort=5, smoothness=4, distance=3, speed=2))
    store.transition(t2, "finish", metrics={"T_p": math.inf, "D_min": 1.25}, end_reason="goal")
    r = store.rate(t2, dict(comfort=5, smoothness=4, distance=3, speed=2))
    assert r.state == "rated"
    assert r.ratings == dict(comfort=5, smoothness=4, distance=3, speed=2)
    assert r.metrics["T_p"] == math.inf and r.metrics["D_min"] == 1.25
    with pytest.raises(ProtocolError, match="already rated"):
        store.rate(t2, dict(comfort=1, smoothness=1, distance=1, speed=1))
    inv = store.transition(t2, "invalid", reason="lidar dropped frames")
    assert inv.state == "invalid" and inv.ratings["comfort"] == 5  # kept
    kinds = [e["kind"] for e in store.events(t2)]
    assert kinds == ["arm", "start", "finish", "rate", "invalid"]


def test_settings_changes_before_first_trial_rebuild_schedules(store):
    p = store.add_participant(PERSON)
    st = store.update_study({"variants": ["SFM", "TSFM"], "repeats": 3})
    assert sorted(st["codes"].values()) == ["A", "B"]
    assert set(st["settings"]["params"]) == {"SFM", "TSFM"}
    assert len(store.trials(p.id)) == 6
    st = store.update_study({"params": {"SFM": {**st["settings"]["params"]["SFM"], "alpha": 100.0}}})
    assert st["settings"]["params"]["SFM"]["alpha"] == 100.0
    with pytest.raises(ValueError, match=r"^params\.SFM\.beta"):
        store.update_study({"params": {"SFM": {"beta": -1.0}}})
    with pytest.raises(ValueError, match=r"^params\.SFM: unknown parameter.*gamma"):
        store.update_study({"params": {"SFM": {"gamma": 1.0}}})
    with pytest.raises(ValueError, match=r"^variants\.1"):
        store.update_study({"variants": ["SFM", "XSFM"]})
    with pytest.raises(ValueError, match=r"^params\.PSFM"):
        store.update_study({"params": {"PSFM": {}}})


def test_everything_survives_reopen_and_recover_interrupts_running(tmp_path):
    data = tmp_path / "d"
    s = Store.open(data, url=f"sqlite:///{data / 'pedsafe.db'}")
    p = s.add_participant(PERSON)
    t = s.trials(p.id)
    s.transition(t[0].id, "arm")
    s.transition(t[0].id, "start")
    s.transition(t[1].id, "arm")  # not realistic (two active) but recover must handle both
    codes = s.study()["codes"]
    s.set_meta("estop", True)
    s.close()
    # An independent reader sees the committed rows in the file.
    con = sqlite3.connect(data / "pedsafe.db")
    assert con.execute("select state from trial where id=?", (t[0].id,)).fetchone()[0] == "running"
    con.close()
    s = Store.open(data, url=f"sqlite:///{data / 'pedsafe.db'}")
    assert s.study()["codes"] == codes
    assert s.get_meta("estop") is True and s.get_meta("missing", 7) == 7
    assert s.recover() == [t[0].id]
    tr = s.trial(t[0].id)
    assert tr.state == "interrupted" and "server stopped" in tr.reason
    assert s.trial(t[1].id).state == "scheduled"
    after = s.trials(p.id)
    assert len(after) == 21 and after[-1].requeued_from == t[0].id
    assert s.recover() == []
    s.close()


def test_tokens_expire(store):
    store.add_token("a" * 64, ttl_s=100)
    store.add_token("b" * 64, ttl_s=-1)
    assert store.token_valid("a" * 64)
    assert not store.token_valid("b" * 64)
    assert not store.token_valid("c" * 64)
    store.drop_token("a" * 64)
    assert not store.token_valid("a" * 64)
