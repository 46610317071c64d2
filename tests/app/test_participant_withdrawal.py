"""Participant codes and withdrawal (issue 14 item 10): codes are unique regardless of case;
a withdrawn participant is kept (trials, audit log) but leaves the statistics and is never
armed or surveyed again."""

from __future__ import annotations

from tests.app.apptest_support import serve


def test_codes_are_unique_regardless_of_case(tmp_path):
    with serve(tmp_path) as s:
        s.register("P01")
        r = s.post("/api/participants", {"code": "p01", "age": 40, "gender": "male", "experience": "none",
                                         "trust": 2, "consent": True})
        assert r.status_code == 409
        assert r.json()["detail"] == "participant code 'p01' already exists (as 'P01'; codes are case-insensitive)"
        assert [p["code"] for p in s.get("/api/participants").json()] == ["P01"]


def test_a_withdrawn_participant_is_kept_but_out_of_the_statistics_and_never_armed_again(tmp_path):
    with serve(tmp_path) as s:
        p = s.register("P01")["participant"]
        other = s.register("P02")["participant"]
        first = s.get(f"/api/participants/{p['id']}").json()["schedule"]
        t = s.run(first[0]["trial_id"])
        assert s.rate(t["id"], p["survey_token"]).status_code == 201
        assert s.get("/api/results").json()["counts"]["rated_complete"] == 1

        # Not while one of their trials is armed.
        assert s.post(f"/api/trials/{first[1]['trial_id']}/arm").status_code == 200
        r = s.post(f"/api/participants/{p['id']}/withdraw", {"reason": "felt unwell"})
        assert r.status_code == 409 and r.json()["detail"] == ("cannot withdraw P01: P01 trial 2 of 20 is armed "
                                                               "(abort it first)")
        assert s.post(f"/api/trials/{first[1]['trial_id']}/disarm").status_code == 200

        r = s.post(f"/api/participants/{p['id']}/withdraw", {"reason": "felt unwell"})
        assert r.status_code == 200 and r.json()["withdrawn"] is True
        assert s.post(f"/api/participants/{p['id']}/withdraw").status_code == 409  # once
        # Kept: the participant, the rated trial, and the audit log with the reason.
        listed = {x["code"]: x for x in s.get("/api/participants").json()}
        assert listed["P01"]["withdrawn"] is True and listed["P02"]["withdrawn"] is False
        assert s.trial(t["id"])["state"] == "rated"
        logged = s.get(f"/api/trials/{t['id']}/events").json()  # the trial's own log stays
        assert [e["kind"] for e in logged][-1] == "rate"
        events = [e for e in s.lab.store.events() if e["kind"] == "withdraw"]
        assert len(events) == 1 and events[0]["detail"] == {"id": p["id"], "code": "P01", "reason": "felt unwell"}
        # Out of the statistics (all 20 of their trials), never armed, nothing more asked.
        res = s.get("/api/results").json()
        assert res["provenance"]["withdrawn"] == 20 and res["counts"]["rated_complete"] == 0
        r = s.post(f"/api/trials/{first[1]['trial_id']}/arm")
        assert r.status_code == 409 and r.json()["detail"] == ("cannot arm P01 trial 2 of 20: P01 has withdrawn "
                                                               "from the study")
        cur = s.c.get("/api/survey/current", params={"token": p["survey_token"]}).json()
        assert cur["status"] == "done"
        # The others go on.
        theirs = s.get(f"/api/participants/{other['id']}").json()["schedule"][0]["trial_id"]
        assert s.post(f"/api/trials/{theirs}/arm").status_code == 200
