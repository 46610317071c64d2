"""Repeat now (issue 14 item 13): an aborted trial's replacement goes from the end of the
schedule to the participant's next trial, so the round keeps its variants together; an
invalid trial can be re-queued and repeated the same way."""

from __future__ import annotations

from tests.app.apptest_support import serve


def order(s, pid):
    """The participant's scheduled trials in arming order: (trial id, k, round, variant code)."""
    trials = sorted(s.get("/api/trials", params={"participant_id": pid}).json(), key=lambda t: t["index"])
    return [(t["id"], t["k"], t["round"], t["variant_code"]) for t in trials if t["state"] == "scheduled"]


def test_the_replacement_of_an_aborted_trial_is_repeated_next_and_keeps_its_round(tmp_path):
    with serve(tmp_path) as s:
        p = s.register("P01")["participant"]
        before = order(s, p["id"])
        first = before[0]
        assert s.post(f"/api/trials/{first[0]}/arm").status_code == 200
        assert s.post(f"/api/trials/{first[0]}/abort", {"reason": "pedestrian stumbled"}).status_code == 200
        aborted = s.trial(first[0])
        rep = aborted["replaced_by"]
        queued = order(s, p["id"])
        assert queued[-1][0] == rep and queued[0][0] == before[1][0]  # re-run at the end: round 1 broken up

        r = s.post(f"/api/trials/{first[0]}/repeat-now")
        assert r.status_code == 200 and r.json()["id"] == rep
        now = order(s, p["id"])
        # The replacement first, with the aborted trial's round, variant and "1 of 20";
        # every other trial in its old order, one place later.
        assert now[0] == (rep, 1, first[2], first[3])
        assert [x[0] for x in now[1:]] == [x[0] for x in before[1:]]
        assert [x[1] for x in now] == list(range(1, 21))
        assert s.get(f"/api/participants/{p['id']}").json()["participant"]["next_trial_id"] == rep
        assert s.post(f"/api/trials/{rep}/arm").status_code == 200  # the server arms it next
        assert [e["kind"] for e in s.get(f"/api/trials/{rep}/events").json()][:2] == ["repeat_now", "arm"]
        # Not while a trial is armed; nor for a trial without a scheduled replacement.
        r = s.post(f"/api/trials/{first[0]}/repeat-now")
        assert r.status_code == 409 and "P01 trial 1 of 20 is armed" in r.json()["detail"]
        assert s.post(f"/api/trials/{rep}/disarm").status_code == 200
        assert s.post(f"/api/trials/{before[1][0]}/repeat-now").status_code == 409


def test_an_invalid_trial_is_requeued_and_repeated_now(tmp_path):
    with serve(tmp_path) as s:
        p = s.register("P01")["participant"]
        before = order(s, p["id"])
        t = s.run(before[0][0])
        assert s.rate(t["id"], p["survey_token"]).status_code == 201
        r = s.post(f"/api/trials/{t['id']}/invalid", {"reason": "lidar recording lost", "requeue": True})
        assert r.status_code == 200 and r.json()["replaced_by"]
        assert s.post(f"/api/trials/{t['id']}/repeat-now").status_code == 200
        assert order(s, p["id"])[0][0] == r.json()["replaced_by"]
