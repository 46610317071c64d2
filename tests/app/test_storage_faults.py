"""Storage faults are states, not hangs (issue 20, item 5), on a live server with its real SQLite file.

The database is made to refuse writes the way a failing disk does, from inside SQLite: each
connection the server checks out runs ``PRAGMA query_only`` as the switch says, so every
commit fails with SQLite's own ``OperationalError`` (as "database or disk is full" does) until
the switch flips back. The series folder is blocked by a file where the folder should be, so
the series cannot be written either (even as root). Each test makes the fault first, then
checks what the console sees, that the robot stops, that nothing is lost, and that the study
goes on once storage is back.
"""

from __future__ import annotations

import logging
import shutil

import pytest
from sqlalchemy import event

from tests.app.apptest_support import serve, wait_for


class StorageSwitch:
    """Turns the store's SQLite read-only (a real refusal by SQLite) and back."""

    def __init__(self, store) -> None:
        self.failing = False
        event.listen(store.engine, "checkout", self._checkout)

    def _checkout(self, dbapi_conn, _record, _proxy) -> None:
        cur = dbapi_conn.cursor()
        cur.execute(f"PRAGMA query_only = {'ON' if self.failing else 'OFF'}")
        cur.close()


def block_series_files(s, tid):
    """No series can be written: the trials folder and the fallback spot are taken."""
    shutil.rmtree(s.lab.store.series_dir)
    s.lab.store.series_dir.write_text("not a folder")
    fallback = s.data_dir / f"series-fallback-{s.lab.store.file_stem(tid)}.npz"
    fallback.mkdir()
    return fallback


def unblock_series_files(s, fallback):
    s.lab.store.series_dir.unlink()
    s.lab.store.series_dir.mkdir()
    fallback.rmdir()


def run_until_the_loop_ends_it(s, tid):
    assert s.post(f"/api/trials/{tid}/arm").status_code == 200
    assert s.post(f"/api/trials/{tid}/start").status_code == 200
    wait_for(lambda: s.trial(tid)["state"] == "running", what="trial running (stored)")


@pytest.fixture
def s(tmp_path):
    with serve(tmp_path) as srv:
        srv.lab.storage.retry_s = 0.2
        srv.switch = StorageSwitch(srv.lab.store)
        yield srv


def test_a_refused_commit_at_a_trials_end_is_shown_kept_and_saved_once_storage_is_back(s):
    p = s.register()
    tids = [x["trial_id"] for x in p["schedule"]]
    run_until_the_loop_ends_it(s, tids[0])
    s.switch.failing = True
    fallback = block_series_files(s, tids[0])
    wait_for(lambda: s.lab.loop.status()["trial"] is None, what="the loop ended the trial")
    wait_for(lambda: s.trial(tids[0])["storage_error"], what="the refused commit shown on the trial")
    t = s.trial(tids[0])
    assert t["state"] == "running"  # what the store still says; the reason is next to it
    assert t["storage_error"].startswith("finish not saved yet (OperationalError: attempt to write a readonly")
    storage = s.get("/api/status").json()["storage"]
    assert storage["ok"] is False and storage["pending"] == [{"trial_id": tids[0], "what": "finish"}]
    assert storage["unsaved_series"] == [tids[0]]  # nowhere to write it: kept in memory
    r = s.post(f"/api/trials/{tids[1]}/arm")
    assert r.status_code == 409 and "storage is failing" in r.json()["detail"]
    # Space comes back: the series is written, the trial finishes, the study goes on.
    unblock_series_files(s, fallback)
    s.switch.failing = False
    # The backlog drops a commit just after it went through, so one read may see the trial
    # finished while the finish is still listed as pending (for that instant): wait for both.
    t = wait_for(lambda: (t := s.trial(tids[0]))["state"] == "finished" and t["storage_error"] is None and t,
                 what="the finish saved")
    assert t["end_reason"] == "goal" and t["metrics"]["D_min"] > 0
    assert t["has_series"] and "once storage recovered" in t["metrics_error"]
    assert s.get(f"/api/trials/{tids[0]}/series.npz").status_code == 200
    assert s.get("/api/status").json()["storage"]["ok"] is True and not s.lab.unsaved_series
    s.rate(tids[0], p["survey_token"])
    assert s.post(f"/api/trials/{tids[1]}/arm").status_code == 200


def test_the_estop_still_latches_and_says_what_is_unsaved_when_storage_fails(s):
    tid = s.register()["schedule"][0]["trial_id"]
    run_until_the_loop_ends_it(s, tid)
    s.switch.failing = True
    r = s.c.post("/api/estop")  # no token, as the E-STOP is sent
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["estop"] is True and body["saved"] is False and body["aborted_trial"] == tid
    # The answer waits only briefly for the store (app/web/routes/estop.py SAVE_WAIT_S): the
    # failure itself, or, on a machine too busy to fail within it, that saving is under way.
    assert body["detail"].startswith(("E-STOP latched: the robot is stopped. Not saved yet (OperationalError",
                                      "E-STOP latched: the robot is stopped. Its recording is still under way.")), body
    assert s.lab.loop.estop_latched
    wait_for(lambda: s.link.robot.v == 0.0, what="the base braked to a halt")
    assert s.lab.store.get_meta("estop", False) is False  # not in the store yet
    # Other writes answer clearly too: 503 naming storage, not a bare 500.
    r = s.c.post("/api/login", json={"password": "correct-horse-battery"})
    assert r.status_code == 503 and r.json()["detail"].startswith("storage failed (OperationalError")
    s.switch.failing = False
    wait_for(lambda: s.lab.store.get_meta("estop", False) is True, what="the latch saved")
    t = wait_for(lambda: (t := s.trial(tid))["state"] == "aborted" and t, what="the abort saved")
    assert t["reason"] == "E-STOP (console)" and t["replaced_by"] and t["has_series"]


def test_an_abort_while_storage_fails_stops_the_robot_and_is_saved_later(s):
    tid = s.register()["schedule"][0]["trial_id"]
    run_until_the_loop_ends_it(s, tid)
    s.switch.failing = True
    r = s.post(f"/api/trials/{tid}/abort", {"reason": "participant hesitated"})
    assert r.status_code == 503, r.text
    assert r.json()["detail"].startswith(f"trial {tid} is stopped, but its abort is not saved yet (")
    assert s.lab.loop.status()["trial"] is None
    wait_for(lambda: s.link.robot.v == 0.0, what="the base braked to a halt")
    s.switch.failing = False
    t = wait_for(lambda: (t := s.trial(tid))["state"] == "aborted" and t, what="the abort saved")
    assert t["reason"] == "participant hesitated" and t["replaced_by"] and t["has_series"]


def test_a_series_no_disk_could_take_is_named_in_the_log_at_shutdown(tmp_path, caplog):
    caplog.set_level(logging.WARNING, logger="pedsafe.lab")
    with serve(tmp_path) as s:
        s.lab.storage.retry_s = 0.2
        switch = StorageSwitch(s.lab.store)
        tid = s.register()["schedule"][0]["trial_id"]
        run_until_the_loop_ends_it(s, tid)
        switch.failing = True
        fallback = block_series_files(s, tid)
        wait_for(lambda: tid in s.lab.unsaved_series, what="series kept in memory")
        fallback.rmdir()  # a little space again, at the fallback spot only
    lines = [r.getMessage() for r in caplog.records]
    assert any(f"trial {tid}: its finish could not be saved before shutdown" in m for m in lines), lines
    assert any(f"trial {tid}: series kept in memory written to" in m for m in lines), lines
    assert fallback.is_file()
    (tmp_path / "data" / "trials").unlink()  # the folder back, for the next start
    with serve(tmp_path) as s:  # the next start: the trial is kept as interrupted, re-queued
        t = s.trial(tid)
        assert t["state"] == "interrupted" and t["replaced_by"]


def test_free_space_is_checked_at_arm(s):
    tid = s.register()["schedule"][0]["trial_id"]
    s.lab.min_free_bytes = shutil.disk_usage(s.data_dir).free + 2**40  # more than this disk has
    r = s.post(f"/api/trials/{tid}/arm")
    assert r.status_code == 409 and "MB free in" in r.json()["detail"], r.text
    assert s.trial(tid)["state"] == "scheduled"
    status = s.get("/api/status").json()["storage"]
    assert 0 < status["free_bytes"] < status["min_free_bytes"]
    s.lab.min_free_bytes = 1
    assert s.post(f"/api/trials/{tid}/arm").status_code == 200
