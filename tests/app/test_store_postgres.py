"""The study database on a real PostgreSQL server (``DATABASE_URL=postgresql+psycopg://...``).

The SQLite store tests run here again, unchanged, against PostgreSQL: they are imported
below and pick up this module's ``store`` fixture. The tests after them cover what only a
server database shows: reopening, an independent connection seeing each confirmed write,
several processes (here: several Store objects, each with its own engine and lock) writing
at once, and the HTTP app on DATABASE_URL.
"""

from __future__ import annotations

import threading
import time
from contextlib import contextmanager

import psycopg
import pytest
from sqlalchemy import event
from sqlalchemy.engine import Engine

from app.store.repository import Store
from app.study.protocol import ProtocolError
from tests.app.apptest_support import serve
from tests.app.test_store import PERSON
from tests.app.test_store import test_default_study_is_table_one_with_four_variants as test_pg_default_study  # noqa: F401
from tests.app.test_store import test_lifecycle_requeue_rating_and_freeze as test_pg_lifecycle_requeue_rating  # noqa: F401
from tests.app.test_store import test_participant_gets_a_counterbalanced_schedule as test_pg_schedule  # noqa: F401
from tests.app.test_store import test_participant_validation as test_pg_participant_validation  # noqa: F401
from tests.app.test_store import test_settings_changes_before_first_trial_rebuild_schedules as test_pg_settings  # noqa: F401
from tests.app.test_store import test_tokens_expire as test_pg_tokens_expire  # noqa: F401

RATING = dict(comfort=5, smoothness=4, distance=3, speed=2)


@pytest.fixture
def store(pg_url, tmp_path):
    s = Store.open(tmp_path / "data", url=pg_url)
    yield s
    s.close()


@pytest.fixture
def peek(pg_url, pg_cluster):
    """An independent psycopg connection (autocommit: each query sees the latest commits)."""
    db = pg_url.rsplit("/", 1)[1]
    with psycopg.connect(pg_cluster.dsn(db), autocommit=True) as con:
        yield lambda sql, *args: con.execute(sql, args).fetchall()


def test_store_uses_postgresql_without_sqlite_pragmas(store, tmp_path, peek):
    assert store.engine.dialect.name == "postgresql" and store.engine.dialect.driver == "psycopg"
    assert not (tmp_path / "data" / "pedsafe.db").exists()
    assert (tmp_path / "data" / "trials").is_dir()  # the series files stay beside, on disk
    assert {r[0] for r in peek("select tablename from pg_tables where schemaname = 'public'")} >= {
        "study", "participant", "trial", "rating", "event", "auth_token", "meta"}


def test_every_confirmed_write_is_visible_to_an_independent_connection(store, peek):
    """Each call has committed before it returns: another connection sees it, and the store leaves
    no transaction open behind it (which would hide the write and hold its locks)."""

    def no_open_transaction():
        return peek("select count(*) from pg_stat_activity where datname = current_database() "
                    "and state like 'idle in transaction%%'")[0][0] == 0

    p = store.add_participant(PERSON)
    assert peek("select code, age, consent from participant where id = %s", p.id) == [("P01", 30, True)]
    assert peek("select count(*) from trial where participant_id = %s", p.id) == [(20,)]
    assert no_open_transaction()
    tid = store.trials(p.id)[0].id
    for action, state in (("arm", "armed"), ("start", "running")):
        store.transition(tid, action)
        assert peek("select state from trial where id = %s", tid) == [(state,)]
        assert no_open_transaction()
    store.transition(tid, "finish", metrics={"T_p": float("inf"), "D_min": 0.75}, end_reason="goal")
    # Strict JSON on the server: the infinite T_p is stored as a string, decoded on the way out.
    assert peek("select state, metrics::text from trial where id = %s", tid)[0][0] == "finished"
    assert '"inf"' in peek("select metrics::text from trial where id = %s", tid)[0][0]
    store.rate(tid, RATING)
    assert peek("select comfort, smoothness, distance, speed from rating where trial_id = %s", tid) == [
        (5, 4, 3, 2)]
    assert peek("select state from trial where id = %s", tid) == [("rated",)]
    store.set_meta("estop", True)
    assert peek("select value::text from meta where key = 'estop'") == [('{"v": true}',)]
    assert no_open_transaction()
    assert store.trial(tid).metrics["T_p"] == float("inf")


def test_everything_survives_reopen_and_recover_interrupts_running(pg_url, tmp_path, peek):
    s = Store.open(tmp_path / "d", url=pg_url)
    p = s.add_participant(PERSON)
    t = s.trials(p.id)
    s.transition(t[0].id, "arm")
    s.transition(t[0].id, "start")
    s.transition(t[1].id, "arm")  # not realistic (two active) but recover must handle both
    codes = s.study()["codes"]
    s.set_meta("estop", True)
    s.close()
    assert peek("select state from trial where id = %s", t[0].id) == [("running",)]
    s = Store.open(tmp_path / "d", url=pg_url)
    try:
        assert peek("select count(*) from study") == [(1,)]  # reopening adds no second study
        assert s.study()["codes"] == codes
        assert s.get_meta("estop") is True and s.get_meta("missing", 7) == 7
        assert s.recover() == [t[0].id]
        tr = s.trial(t[0].id)
        assert tr.state == "interrupted" and "server stopped" in tr.reason
        assert s.trial(t[1].id).state == "scheduled" and s.trial(t[1].id).armed_at is None
        after = s.trials(p.id)
        assert len(after) == 21 and after[-1].requeued_from == t[0].id
        assert after[-1].variant == t[0].variant and after[-1].state == "scheduled"
        assert tr.replaced_by == after[-1].id
        assert s.recover() == []
        assert peek("select state from trial where id = %s", t[0].id) == [("interrupted",)]
    finally:
        s.close()


# ----------------------------------------------------------------------------- several writers
# A PostgreSQL database may be shared by several processes (the server, `pedsafe demo`, a second
# server). Each Store below has its own engine and its own in-process write lock, as a separate
# process would. The first writer is held just before its COMMIT, the second started, and released
# only once the second waits on a lock in the server, so the interleaving is the same on every run.

@contextmanager
def first_commit_held(target):
    """Hold the first COMMIT on ``target`` (an Engine, or the Engine class) until released."""
    reached, release = threading.Event(), threading.Event()

    def hold(_conn):
        reached.set()
        release.wait(60)

    event.listen(target, "commit", hold, once=True)
    try:
        yield reached, release
    finally:
        release.set()
        if event.contains(target, "commit", hold):
            event.remove(target, "commit", hold)


def run_in_thread(fn, *args):
    out: dict = {}

    def body():
        try:
            out["value"] = fn(*args)
        except BaseException as exc:  # reported by the test, not lost in the thread
            out["error"] = exc

    th = threading.Thread(target=body, daemon=True)
    th.start()
    return th, out


def wait_until_blocked(peek, second: threading.Thread, timeout=30.0):
    """Until some backend of this database waits on a lock (the second writer, queued), or the
    second writer is done without waiting (its result then shows what it did not see)."""
    waiting = ("select count(*) from pg_stat_activity where datname = current_database() "
               "and wait_event_type = 'Lock'")
    deadline = time.monotonic() + timeout
    while second.is_alive() and peek(waiting)[0][0] == 0:
        assert time.monotonic() < deadline, "the second writer neither waited nor finished"
        time.sleep(0.01)


def race(peek, hold_on, first, second):
    with first_commit_held(hold_on) as (reached, release):
        t1, r1 = run_in_thread(first)
        assert reached.wait(30), r1
        t2, r2 = run_in_thread(second)
        wait_until_blocked(peek, t2)
        release.set()
        t1.join(30)
        t2.join(30)
    assert not t1.is_alive() and not t2.is_alive()
    return r1, r2


@pytest.fixture
def two_stores(pg_url, tmp_path):
    a = Store.open(tmp_path / "a", url=pg_url)
    b = Store.open(tmp_path / "b", url=pg_url)
    yield a, b
    a.close()
    b.close()


def test_duplicate_code_from_a_second_writer_is_the_same_conflict(two_stores, peek):
    a, b = two_stores
    r1, r2 = race(peek, a.engine, lambda: a.add_participant(PERSON), lambda: b.add_participant(PERSON))
    assert "error" not in r1 and r1["value"].code == "P01"
    assert isinstance(r2.get("error"), ProtocolError), r2  # not a bare IntegrityError (HTTP 500)
    assert "already exists" in str(r2["error"])
    assert peek("select count(*) from participant") == [(1,)]
    assert peek("select count(*) from trial") == [(20,)]


def test_second_writer_sees_the_first_writers_transition(two_stores, peek):
    """Arming the same trial twice at once: one wins, the other is refused (no lost update)."""
    a, b = two_stores
    tid = a.trials(a.add_participant(PERSON).id)[0].id
    r1, r2 = race(peek, a.engine, lambda: a.transition(tid, "arm", armed_at=1.0),
                  lambda: b.transition(tid, "arm", armed_at=2.0))
    assert "error" not in r1 and r1["value"].state == "armed"
    assert isinstance(r2.get("error"), ProtocolError), r2
    assert peek("select state, armed_at from trial where id = %s", tid) == [("armed", 1.0)]
    assert [e["kind"] for e in a.events(tid)] == ["arm"]


def test_participant_indexes_stay_distinct_under_concurrent_registration(two_stores, peek):
    """The schedule is indexed by participant (Williams design): two writers must not both take index 0."""
    a, b = two_stores
    r1, r2 = race(peek, a.engine, lambda: a.add_participant(PERSON),
                  lambda: b.add_participant({**PERSON, "code": "P02"}))
    assert "error" not in r1 and "error" not in r2, (r1, r2)
    assert sorted(r["value"].index for r in (r1, r2)) == [0, 1]
    first = [[v for (v,) in peek("select variant from trial where participant_id = %s and index <= 4 "
                                 "order by index", r["value"].id)] for r in (r1, r2)]
    assert first[0] != first[1] and sorted(first[0]) == sorted(first[1])


def test_two_stores_opening_an_empty_database_at_once(pg_url, tmp_path, peek):
    """Two servers starting together on a fresh database: both open, one study, one schema."""
    stores = []
    r1, r2 = race(peek, Engine, lambda: stores.append(Store.open(tmp_path / "a", url=pg_url)),
                  lambda: stores.append(Store.open(tmp_path / "b", url=pg_url)))
    try:
        assert "error" not in r1 and "error" not in r2, (r1, r2)
        assert peek("select id from study") == [(1,)]
        assert stores[0].study()["codes"] == stores[1].study()["codes"]
    finally:
        for s in stores:
            s.close()


# ----------------------------------------------------------------------------- the HTTP app

def test_app_on_database_url(pg_url, tmp_path, monkeypatch, peek):
    monkeypatch.setenv("DATABASE_URL", pg_url)
    with serve(tmp_path) as srv:
        p = srv.register("P07", age=52)
        pid = p["participant"]["id"]
        assert peek("select code, age from participant where id = %s", pid) == [("P07", 52)]
        got = srv.get(f"/api/participants/{pid}")
        assert got.status_code == 200, got.text
        assert (got.json()["participant"]["code"], got.json()["participant"]["age"]) == ("P07", 52)
        assert [t["trial_id"] for t in got.json()["schedule"]] == [t["trial_id"] for t in p["schedule"]]
        assert srv.post("/api/participants", {**PERSON, "code": "P07"}).status_code == 409
        tid = p["schedule"][0]["trial_id"]
        done = srv.run(tid)
        assert done["state"] == "finished" and done["metrics"]["D_min"] > 0
        assert srv.rate(tid, p["survey_token"]).status_code == 201
        assert srv.rate(tid, p["survey_token"]).status_code == 409
        assert peek("select state from trial where id = %s", tid) == [("rated",)]
        res = srv.get("/api/results")
        assert res.status_code == 200, res.text
    assert not (tmp_path / "data" / "pedsafe.db").exists()
