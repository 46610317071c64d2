"""Every HTTP/WebSocket endpoint and trial state transition, on a live app with a real SQLite file."""

from __future__ import annotations

import csv
import io
import json
import math
import time

import numpy as np
import pytest
from starlette.websockets import WebSocketDisconnect

from tests.app.apptest_support import PASSWORD, PERSON, serve, wait_for


@pytest.fixture
def s(tmp_path):
    with serve(tmp_path) as srv:
        yield srv


def loc_fields(resp):
    return [tuple(e["loc"]) for e in resp.json()["detail"]]


def no_variant_anywhere(obj):
    if isinstance(obj, dict):
        return all(k not in ("variant", "variant_code", "codes") and no_variant_anywhere(v) for k, v in obj.items())
    if isinstance(obj, list):
        return all(no_variant_anywhere(v) for v in obj)
    return True


# ----------------------------------------------------------------------------- auth

def test_login_tokens_and_logout(s):
    assert s.c.post("/api/login", json={"password": "wrong"}).status_code == 401
    r = s.c.post("/api/login", json={})
    assert r.status_code == 422 and ("body", "password") in loc_fields(r)
    assert s.c.get("/api/study").status_code == 401
    assert s.c.get("/api/study", headers={"Authorization": "Bearer nope"}).status_code == 401
    assert s.get("/api/study").status_code == 200
    tok = s.c.post("/api/login", json={"password": PASSWORD}).json()["token"]
    h = {"Authorization": f"Bearer {tok}"}
    assert s.c.post("/api/logout", headers=h).status_code == 204
    assert s.c.get("/api/study", headers=h).status_code == 401
    assert s.get("/api/study").status_code == 200  # other sessions unaffected


def test_survey_token_cannot_use_experimenter_endpoints(s):
    p = s.register()
    tid = p["schedule"][0]["trial_id"]
    sh = {"Authorization": f"Bearer {p['survey_token']}"}
    for method, path in [("get", "/api/study"), ("put", "/api/study"), ("get", "/api/participants"),
                         ("post", "/api/participants"), ("get", f"/api/participants/{p['participant']['id']}"),
                         ("get", f"/api/trials/{tid}"), ("get", "/api/trials"),
                         ("post", f"/api/trials/{tid}/arm"), ("post", f"/api/trials/{tid}/start"),
                         ("post", f"/api/trials/{tid}/abort"), ("post", f"/api/trials/{tid}/invalid"),
                         ("post", "/api/teleop/stop"), ("post", "/api/estop/clear"), ("get", "/api/results"),
                         ("get", "/api/export/trials.csv"), ("get", "/api/status")]:
        r = getattr(s.c, method)(path, headers=sh)
        assert r.status_code == 403, (method, path, r.status_code)
    assert s.trial(tid)["state"] == "scheduled"
    for path in ("/ws/teleop", "/ws/telemetry"):
        with s.c.websocket_connect(f"{path}?token={p['survey_token']}") as ws:
            with pytest.raises(WebSocketDisconnect) as exc:
                ws.receive_text()
            assert exc.value.code == 4403
        with s.c.websocket_connect(f"{path}?token=garbage") as ws:
            with pytest.raises(WebSocketDisconnect) as exc:
                ws.receive_text()
            assert exc.value.code == 4401


# ----------------------------------------------------------------------------- study

def test_study_defaults_update_validation_and_freeze(s):
    st = s.get("/api/study").json()
    assert st["variants"] == ["SFM", "TSFM", "PSFM", "PTSFM"] and st["repeats"] == 5
    assert st["blinded"] is True and st["codes"] is None and st["letters"] == ["A", "B", "C", "D"]
    assert st["params"]["PSFM"]["t_h"] == 2.0 and st["params"]["SFM"]["t_h"] == 0.0
    p = s.register()
    r = s.put("/api/study", {"repeats": 2})
    assert r.status_code == 200 and r.json()["trials_per_participant"] == 8
    assert len(s.get(f"/api/participants/{p['participant']['id']}").json()["schedule"]) == 8
    for body, field in [({"repeats": 0}, ("body", "repeats")), ({"variants": ["X SFM"]}, ("body", "variants", 0)),
                        ({"colour": "red"}, ("body", "colour")), ({"timeout_s": -1}, ("body", "timeout_s")),
                        ({"scenario": "a b"}, ("body", "scenario"))]:
        r = s.put("/api/study", body)
        assert r.status_code == 422 and field in loc_fields(r), (body, r.json())
    # A well-formed name that is neither the paper's nor one of the study's navigators.
    r = s.put("/api/study", {"variants": ["XSFM"]})
    assert r.status_code == 422 and r.json()["detail"].startswith("variants.0: unknown variant 'XSFM'")
    r = s.put("/api/study", {"scenario": "moon"})
    assert r.status_code == 422 and r.json()["detail"].startswith("scenario: unknown scenario 'moon'")
    r = s.put("/api/study", {"params": {"SFM": {"beta": -2}}})
    assert r.status_code == 422 and r.json()["detail"].startswith("params.SFM.beta:")
    r = s.put("/api/study", {"params": {"SFM": {"alpha": True}}})  # not silently 1.0
    assert r.status_code == 422 and "alpha" in r.text
    r = s.put("/api/study", {"params": {"TSFM": {"alpha": 150.0}}})
    assert r.status_code == 200 and r.json()["params"]["TSFM"]["alpha"] == 150.0
    assert r.json()["params"]["TSFM"]["t_cr"] == 2.5  # the rest kept
    s.post(f"/api/trials/{p['schedule'][0]['trial_id']}/arm")
    r = s.put("/api/study", {"repeats": 3})
    assert r.status_code == 409 and "frozen" in r.json()["detail"]
    r = s.put("/api/study", {"params": {"TSFM": {"alpha": 100.0}}})
    assert r.status_code == 409
    r = s.put("/api/study", {"blinded": False})
    assert r.status_code == 200 and r.json()["codes"] is not None and r.json()["frozen"] is True
    first = s.trial(p["schedule"][0]["trial_id"])
    assert first["variant"] in ("SFM", "TSFM", "PSFM", "PTSFM")
    assert r.json()["codes"][first["variant"]] == first["variant_code"]


# ----------------------------------------------------------------------------- participants

def test_participants_create_list_get_and_validation(s):
    out = s.register()
    part, sched = out["participant"], out["schedule"]
    assert part["code"] == "P01" and part["total"] == 20 and part["done"] == 0
    assert out["survey_url"].endswith(f"/survey.html?token={out['survey_token']}")
    assert [x["index"] for x in sched] == list(range(1, 21))
    assert all(x["variant"] is None and x["variant_code"] in "ABCD" for x in sched)
    assert part["next_trial_id"] == sched[0]["trial_id"]
    r = s.post("/api/participants", PERSON)
    assert r.status_code == 409 and "already exists" in r.json()["detail"]
    for bad, field in [({"consent": False}, "consent"), ({"age": 10}, "age"), ({"trust": 6}, "trust"),
                       ({"gender": "cat"}, "gender"), ({"code": "Jane Doe"}, "code"),
                       ({"experience": "lots"}, "experience")]:
        r = s.post("/api/participants", {**PERSON, "code": "P99", **bad})
        assert r.status_code == 422 and ("body", field) in loc_fields(r), (bad, r.json())
    body = dict(PERSON, code="P98")
    del body["consent"]
    r = s.post("/api/participants", body)
    assert r.status_code == 422 and ("body", "consent") in loc_fields(r)
    s.register("P02")
    lst = s.get("/api/participants").json()
    assert [p["code"] for p in lst] == ["P01", "P02"]
    one = s.get(f"/api/participants/{lst[1]['id']}").json()
    assert one["participant"]["index"] == 1
    assert [x["variant_code"] for x in one["schedule"][:4]] != [x["variant_code"] for x in sched[:4]]
    assert s.get("/api/participants/999").status_code == 404
    assert s.get("/api/trials", params={"participant_id": 999}).status_code == 404
    assert len(s.get("/api/trials").json()) == 40


# ----------------------------------------------------------------------------- trials

def test_full_trial_lifecycle_with_survey(s):
    p = s.register()
    tok = p["survey_token"]
    tid = p["schedule"][0]["trial_id"]
    r = s.post(f"/api/trials/{tid}/arm")
    assert r.status_code == 200 and r.json()["state"] == "armed"
    assert r.json()["live"]["phase"] == "armed"
    scenario, seed, traits = s.link.resets[-1]
    assert scenario == "facing" and traits is not None  # world reset with this participant's pedestrian
    r = s.post(f"/api/trials/{tid}/start")
    assert r.status_code == 200
    assert r.json()["countdown_s"] == pytest.approx(3.0 / 20.0)
    assert r.json()["trial"]["live"]["phase"] in ("countdown", "running")
    t = wait_for(lambda: (x := s.trial(tid))["state"] == "finished" and x, what="finish")
    assert t["end_reason"] == "goal" and t["has_series"] and t["started_at"] < t["ended_at"]
    m = t["metrics"]
    assert m["passed"] is True and 0 < m["D_min"] < 2 and m["duration"] > 5
    raw = s.get(f"/api/trials/{tid}/series.npz")
    assert raw.status_code == 200
    z = np.load(io.BytesIO(raw.content))
    # The stored D_min agrees with the recorded series (sample minimum >= interpolated minimum).
    d = np.hypot(*(z["robot_xy"] - z["ped_xy"][:, 0]).T)
    assert m["D_min"] <= d.min() + 1e-9 and m["D_min"] > d.min() - 0.05
    cur = s.c.get("/api/survey/current", params={"token": tok})
    assert cur.json() == {"participant_code": "P01", "status": "rate", "trial": {"id": tid, "k": 1, "n": 20},
                          "rated": 0, "total": 20}
    assert no_variant_anywhere(cur.json())
    r = s.rate(tid, tok)
    assert r.status_code == 201 and r.json() == {"ok": True, "trial_id": tid, "k": 1, "n": 20}
    assert no_variant_anywhere(r.json())
    r = s.rate(tid, tok)
    assert r.status_code == 409 and "already rated" in r.json()["detail"]
    t = s.trial(tid)
    assert t["state"] == "rated" and t["ratings"] == dict(comfort=4, smoothness=3, distance=5, speed=4)
    assert s.c.get("/api/survey/current", params={"token": tok}).json()["status"] == "wait"
    assert s.get(f"/api/participants/{p['participant']['id']}").json()["participant"]["done"] == 1
    kinds = [e["kind"] for e in s.get(f"/api/trials/{tid}/events").json()]
    assert kinds == ["arm", "countdown", "start", "finish", "rate"]
    assert s.get("/api/trials/999/events").status_code == 404
    meta = json.loads(str(z["meta"]))
    assert meta["variant"] is None and meta["params"] is None  # blinded: the file does not tell


def test_arm_and_start_conflicts(s):
    p1, p2 = s.register("P01"), s.register("P02")
    t1 = [x["trial_id"] for x in p1["schedule"]]
    t2 = [x["trial_id"] for x in p2["schedule"]]
    for action in ("arm", "start", "abort", "disarm"):
        assert s.post(f"/api/trials/999/{action}").status_code == 404
    assert s.post("/api/trials/999/invalid", {"reason": "x"}).status_code == 404
    assert s.get("/api/trials/999").status_code == 404
    r = s.post(f"/api/trials/{t1[1]}/arm")
    # A person reads trials as participant + "k of n", not by database id.
    assert r.status_code == 409 and r.json()["detail"] == ("cannot arm P01 trial 2 of 20: P01 trial 1 of 20 "
                                                           "comes first in this participant's schedule")
    r = s.post(f"/api/trials/{t1[0]}/start")
    assert r.status_code == 409 and "must be armed" in r.json()["detail"]
    s.link.stale_perception = True
    r = s.post(f"/api/trials/{t1[0]}/arm")
    assert r.status_code == 409 and "not healthy" in r.json()["detail"] and "perception" in r.json()["detail"]
    assert s.trial(t1[0])["state"] == "scheduled"
    s.link.stale_perception = False
    assert s.post(f"/api/trials/{t1[0]}/arm").status_code == 200
    r = s.post(f"/api/trials/{t2[0]}/arm")
    assert r.status_code == 409 and r.json()["detail"] == "cannot arm P02 trial 1 of 20: P01 trial 1 of 20 is armed"
    r = s.post(f"/api/trials/{t1[0]}/arm")
    assert r.status_code == 409 and "it is armed" in r.json()["detail"]
    r = s.post(f"/api/trials/{t1[0]}/disarm")
    assert r.status_code == 200 and r.json()["state"] == "scheduled"
    assert s.post(f"/api/trials/{t1[0]}/disarm").status_code == 409
    s.post(f"/api/trials/{t1[0]}/arm")
    assert s.post(f"/api/trials/{t1[0]}/start").status_code == 200
    r = s.post(f"/api/trials/{t1[0]}/start")
    assert r.status_code == 409
    assert s.post(f"/api/trials/{t1[0]}/disarm").status_code == 409
    wait_for(lambda: s.trial(t1[0])["state"] == "finished")
    r = s.post(f"/api/trials/{t1[1]}/arm")
    assert r.status_code == 409 and r.json()["detail"] == ("cannot arm P01 trial 2 of 20: P01 trial 1 of 20 awaits "
                                                           "the participant's rating (or mark it invalid)")
    # Another participant may go meanwhile.
    assert s.post(f"/api/trials/{t2[0]}/arm").status_code == 200
    assert s.post(f"/api/trials/{t2[0]}/disarm").status_code == 200
    assert s.rate(t1[0], p1["survey_token"]).status_code == 201
    assert s.post(f"/api/trials/{t1[1]}/arm").status_code == 200


def test_abort_requeues_and_keeps_counter(s):
    p = s.register()
    tids = [x["trial_id"] for x in p["schedule"]]
    s.post(f"/api/trials/{tids[0]}/arm")
    s.post(f"/api/trials/{tids[0]}/start")
    wait_for(lambda: s.trial(tids[0])["state"] == "running", what="running")
    # A NUL in free text is refused up front (PostgreSQL could not store it).
    r = s.post(f"/api/trials/{tids[0]}/abort", {"reason": "bad\u0000reason"})
    assert r.status_code == 422 and ("body", "reason") in loc_fields(r)
    assert s.trial(tids[0])["state"] == "running"
    r = s.post(f"/api/trials/{tids[0]}/abort", {"reason": "participant hesitated"})
    assert r.status_code == 200
    t = r.json()
    assert t["state"] == "aborted" and t["reason"] == "participant hesitated" and t["replaced_by"]
    assert t["has_series"]  # what was recorded is kept
    repl = s.trial(t["replaced_by"])
    assert repl["state"] == "scheduled" and repl["index"] == 21 and repl["requeued_from"] == tids[0]
    assert repl["variant_code"] == t["variant_code"] and repl["n"] == 20 and repl["k"] == 20
    assert s.trial(tids[1])["k"] == 1
    r = s.post(f"/api/trials/{tids[0]}/abort")
    assert r.status_code == 409 and "aborted" in r.json()["detail"]
    assert s.post(f"/api/trials/{tids[1]}/abort").status_code == 409  # scheduled
    # Abort during the countdown and while armed (no body: default reason).
    s.post(f"/api/trials/{tids[1]}/arm")
    r = s.post(f"/api/trials/{tids[1]}/abort")
    assert r.status_code == 200 and r.json()["reason"] == "aborted by the experimenter"
    assert s.get(f"/api/participants/{p['participant']['id']}").json()["participant"]["total"] == 20
    r = s.post(f"/api/trials/{tids[2]}/abort", {"reason": ""})
    assert r.status_code == 422 and ("body", "reason") in loc_fields(r)


def test_invalid_keeps_trial_with_reason_and_optional_requeue(s):
    p = s.register()
    tids = [x["trial_id"] for x in p["schedule"]]
    r = s.post(f"/api/trials/{tids[0]}/invalid", {"reason": "x"})
    assert r.status_code == 409 and "scheduled" in r.json()["detail"]
    s.run(tids[0])
    r = s.post(f"/api/trials/{tids[0]}/invalid", {})
    assert r.status_code == 422 and ("body", "reason") in loc_fields(r)
    r = s.post(f"/api/trials/{tids[0]}/invalid", {"reason": "lidar recording lost", "requeue": True})
    t = r.json()
    assert r.status_code == 200 and t["state"] == "invalid" and t["reason"] == "lidar recording lost"
    assert t["metrics"] is not None and t["replaced_by"]
    assert s.rate(tids[0], p["survey_token"]).status_code == 409  # invalid is not finished
    assert s.c.get("/api/survey/current", params={"token": p["survey_token"]}).json()["status"] == "wait"
    assert s.post(f"/api/trials/{tids[1]}/arm").status_code == 200  # no longer blocks the next trial


def test_timeout_ends_trial_and_one_without_an_encounter_is_never_offered_for_rating(s):
    s.put("/api/study", {"timeout_s": 1.0})
    p = s.register()
    t = s.run(p["schedule"][0]["trial_id"], until=("invalid",))
    assert t["end_reason"] == "timeout"
    r = s.get(f"/api/trials/{t['id']}/series.npz")
    assert 'filename="P01-trial-1-of-20.npz"' in r.headers["content-disposition"]  # as a person names it
    z = np.load(io.BytesIO(r.content))
    assert 1.0 <= z["t"][-1] < 1.2  # trial time is the link's clock, not the wall clock
    # 1 s into a 30 m corridor the pedestrian has not passed: nothing to rate.
    assert t["metrics"]["passed"] is False
    assert t["state"] == "invalid" and t["reason"] == "no encounter: the pedestrian never passed the robot"
    assert t["replaced_by"]
    assert s.c.get("/api/survey/current", params={"token": p["survey_token"]}).json()["status"] == "wait"
    assert s.rate(t["id"], p["survey_token"]).status_code == 409


# ----------------------------------------------------------------------------- survey

def test_survey_validation_and_token_restrictions(s):
    p1, p2 = s.register("P01"), s.register("P02")
    t1 = p1["schedule"][0]["trial_id"]
    r = s.rate(t1, p1["survey_token"])
    assert r.status_code == 409 and "scheduled" in r.json()["detail"]
    s.run(t1)
    r = s.rate(t1, p2["survey_token"])
    assert r.status_code == 403 and "another participant" in r.json()["detail"]
    r = s.rate(t1, s.token)  # the experimenter's token is not a survey token
    assert r.status_code == 401
    r = s.c.post(f"/api/trials/{t1}/survey", json=dict(comfort=1, smoothness=1, distance=1, speed=1))
    assert r.status_code == 401
    for bad, field in [({"comfort": 6}, "comfort"), ({"smoothness": 0}, "smoothness"),
                       ({"distance": 3.5}, "distance"), ({"speed": "4"}, "speed"), ({"extra": 1}, "extra")]:
        r = s.rate(t1, p1["survey_token"], **bad)
        assert r.status_code == 422 and ("body", field) in loc_fields(r), (bad, r.json())
    assert s.trial(t1)["state"] == "finished"
    r = s.c.post(f"/api/trials/{t1}/survey?token={p1['survey_token']}",
                 json=dict(comfort=2, smoothness=2, distance=2, speed=2))
    assert r.status_code == 201
    assert s.rate(999, p1["survey_token"]).status_code == 404
    assert s.c.get("/api/survey/current").status_code == 401
    assert s.c.get("/api/survey/current", params={"token": "x"}).status_code == 401
    cur = s.c.get("/api/survey/current", headers={"Authorization": f"Bearer {p2['survey_token']}"}).json()
    assert cur["participant_code"] == "P02" and cur["status"] == "wait" and cur["rated"] == 0


# ----------------------------------------------------------------------------- safety

def test_estop_stops_latches_and_blocks_until_cleared(s):
    p = s.register()
    tids = [x["trial_id"] for x in p["schedule"]]
    s.post(f"/api/trials/{tids[0]}/arm")
    s.post(f"/api/trials/{tids[0]}/start")
    wait_for(lambda: s.link.robot.v > 0.2, what="robot moving")
    r = s.c.post("/api/estop")  # no token needed
    body = r.json()
    assert r.status_code == 200 and body["estop"] is True and body["aborted_trial"] == tids[0]
    # Answered once the robot is stopped; the store's record follows within 0.1 s, or the answer
    # says it is still under way.
    assert body["saved"] is True or "under way" in body["detail"], body
    t = wait_for(lambda: (t := s.trial(tids[0]))["state"] == "aborted" and t, what="the abort recorded")
    assert t["reason"] == "E-STOP (console)" and t["replaced_by"]
    wait_for(lambda: s.lab.store.get_meta("estop", False) is True, what="the latch recorded")
    wait_for(lambda: s.get("/api/status").json()["mode"] == "stopped", what="stopped mode")
    n = len(s.link.commands)
    wait_for(lambda: len(s.link.commands) > n + 20, what="more ticks")
    assert all(c == (0.0, 0.0) for c in s.link.commands[n:])
    wait_for(lambda: s.link.robot.v == 0.0, what="the base braked to a halt")
    h = s.c.get("/api/health").json()
    assert h["estop"] is True and h["ok"] is False and h["mode"] == "stopped"
    r = s.post(f"/api/trials/{tids[1]}/arm")
    assert r.status_code == 409 and "E-STOP" in r.json()["detail"]
    assert s.c.post("/api/estop/clear").status_code == 401
    assert s.link.health().estop  # the console's E-STOP latched the link's own too
    # (a base that still reports its E-STOP refuses the clear: tests/app/test_safety_paths.py)
    assert s.post("/api/estop/clear").json() == {"estop": False, "aborted_trial": None, "saved": True,
                                                  "detail": None}
    assert not s.link.health().estop
    assert s.c.get("/api/health").json()["estop"] is False
    assert s.post(f"/api/trials/{tids[1]}/arm").status_code == 200
    r = s.c.post("/api/estop").json()
    assert r["aborted_trial"] == tids[1]  # an armed trial is aborted too
    wait_for(lambda: s.trial(tids[1])["state"] == "aborted", what="the armed trial aborted")


def now_ms():
    """A teleop message's send time [ms] (the console sends its page clock's)."""
    return time.monotonic() * 1e3


def test_teleop_websocket_deadman_and_stop(s):
    with s.c.websocket_connect(f"/ws/teleop?token={s.token}") as ws:
        ws.send_text(json.dumps({"deadman": True, "v": 0.4, "omega": 0.0, "t": now_ms()}))
        assert ws.receive_json() == {"type": "teleop", "ok": True, "reason": None,
                                     "limits": {"v": 1.0, "omega": 1.5}}
        n = len(s.link.commands)
        wait_for(lambda: any(v == 0.4 for v, _ in s.link.commands[n:]), what="teleop command")
        assert s.get("/api/status").json()["teleop"] in (True, False)
        ws.send_text(json.dumps({"deadman": True, "v": 9.0, "omega": 0.0, "t": now_ms()}))
        ws.receive_json()
        wait_for(lambda: s.link.commands[-1][0] == 1.0, what="capped")
        ws.send_text(json.dumps({"deadman": False, "v": 0.4, "omega": 0.0}))
        ws.receive_json()
        wait_for(lambda: s.link.commands[-1] == (0.0, 0.0), what="stop on release")
        ws.send_text("not json")
        assert ws.receive_json()["reason"] == "message: not JSON"
        ws.send_text(json.dumps({"deadman": "yes", "v": 0.1}))
        assert ws.receive_json()["reason"].startswith("deadman:")
        ws.send_text(json.dumps({"deadman": True, "v": None}))
        assert ws.receive_json()["reason"].startswith("v:")
        ws.send_text(json.dumps({"deadman": True, "v": 0.3}))  # no send time: cannot be paced
        assert ws.receive_json()["reason"].startswith("t: the send time")
        # silence: the 150 ms watchdog (wall time) stops the robot by itself
        ws.send_text(json.dumps({"deadman": True, "v": 0.3, "omega": 0.0, "t": now_ms()}))
        ws.receive_json()
        wait_for(lambda: s.link.commands[-1][0] == 0.3, what="moving")
        wait_for(lambda: s.link.commands[-1] == (0.0, 0.0), what="watchdog stop", timeout=5)
        ws.send_text(json.dumps({"deadman": True, "v": 0.3, "omega": 0.0, "t": now_ms()}))
        ws.receive_json()
        wait_for(lambda: s.link.commands[-1][0] == 0.3, what="moving again")
    # disconnect stops at once
    assert s.lab.loop.status()["teleop"] is False
    assert s.post("/api/teleop/stop").json() == {"teleop": False}
    # refused while a trial is armed, and under E-STOP
    p = s.register()
    s.post(f"/api/trials/{p['schedule'][0]['trial_id']}/arm")
    with s.c.websocket_connect(f"/ws/teleop?token={s.token}") as ws:
        ws.send_text(json.dumps({"deadman": True, "v": 0.4, "omega": 0.0, "t": now_ms()}))
        r = ws.receive_json()
        assert r["ok"] is False and "teleop is disabled" in r["reason"]
        s.c.post("/api/estop")
        ws.send_text(json.dumps({"deadman": True, "v": 0.4, "omega": 0.0, "t": now_ms()}))
        r = ws.receive_json()
        assert r["ok"] is False and r["reason"] == "E-STOP is latched"


def _strict_json(text):
    def bad(c):
        raise AssertionError(f"non-finite {c} in telemetry")
    return json.loads(text, parse_constant=bad)


def test_telemetry_websocket_messages(s):
    keys = {"type", "t", "mode", "estop", "teleop", "simulated", "trial", "robot", "goal", "peds", "walls",
            "forces", "s", "pttc", "dist", "cmd", "health", "loop", "latency", "realtime", "storage", "put_back"}
    with s.c.websocket_connect(f"/ws/telemetry?token={s.token}&hz=50") as ws:
        m = _strict_json(ws.receive_text())
        assert set(m) == keys and m["type"] == "tick" and m["trial"] is None and m["forces"] is None
        assert m["put_back"] is False  # the embedded simulator: no emulator reset to offer
        assert set(m["robot"]) == {"x", "y", "theta", "v", "omega"}
        np.testing.assert_allclose(m["walls"], s.link.world.walls, atol=1e-4)
        assert set(m["loop"]) >= {"period_p50_ms", "period_p99_ms", "compute_p50_ms", "compute_p99_ms",
                                  "jitter_p99_ms"}
        assert set(m["health"]) >= {"ok", "link_up", "estop", "odom_age", "perception_age", "reasons"}
        assert m["storage"]["ok"] is True and m["storage"]["pending"] == [] and m["storage"]["free_bytes"] > 0
        p = s.register()
        tid = p["schedule"][0]["trial_id"]
        s.post(f"/api/trials/{tid}/arm")
        s.post(f"/api/trials/{tid}/start")
        seen_running = None
        for _ in range(2000):
            m = _strict_json(ws.receive_text())
            if m["mode"] == "trial":
                seen_running = m
                break
        assert seen_running is not None
        m = seen_running
        assert m["trial"]["id"] == tid and m["trial"]["state"] == "running" and m["trial"]["elapsed"] >= 0
        f = m["forces"]
        assert len(f["des"]) == 2 and len(f["soc"]) == 1 and len(f["total"]) == 2
        assert len(f["bnd"]) == len(s.link.world.walls)
        assert len(m["peds"]) == 1 and len(m["peds"][0]) == 4 and len(m["pttc"]) == 1
        rx, ry = m["robot"]["x"], m["robot"]["y"]
        px, py = m["peds"][0][:2]
        assert m["dist"] == pytest.approx(math.hypot(px - rx, py - ry), abs=1e-3)
        np.testing.assert_allclose(np.add(np.add(f["des"], np.sum(f["soc"], axis=0)), np.sum(f["bnd"], axis=0)),
                                   f["total"], atol=1e-2)


def test_telemetry_sends_null_for_infinite_pttc():
    from app.control.ticks import TickRecord
    from app.web.routes.telemetry import telemetry_message
    from nav_core import Variant, navigate, params_for
    from robot_link.sim_link import SimLink

    link = SimLink("facing", autostart=False)
    o = link.observe()  # pedestrian standing still, robot at rest: not approaching -> inf
    nav = navigate(o.robot, o.ped_pos, o.ped_vel, o.walls, o.goal, params_for(Variant.TSFM), Variant.TSFM)
    assert math.isinf(nav.pttc[0])
    rec = TickRecord(t=0.0, obs=o, nav=nav, v_cmd=0.0, omega_cmd=0.0, mode="trial", health=link.health(),
                     compute_s=0.001, period_s=0.02, trial_id=1)
    m = telemetry_message(rec, {"trial": None, "estop": False, "teleop": False}, {}, True)
    text = json.dumps(m, allow_nan=False)
    assert json.loads(text)["pttc"] == [None]
    assert m["latency"] is None  # the simulator senses at the tick
    lat = {"latency_n": 3, "sample_to_cmd_p50_ms": 2.0}
    assert telemetry_message(rec, {"trial": None}, {}, False, lat)["latency"] == lat
    assert m["realtime"] is None  # nor a real-time path
    rt = {"priority": 40, "threads": ["odom callback", "pedsafe-control"], "refused": None}
    assert telemetry_message(rec, {"trial": None}, {}, False, lat, rt)["realtime"] == rt
    assert telemetry_message(None, {}, {}, True) == {"type": "waiting"}


# ----------------------------------------------------------------------------- results, export, misc

def test_results_figures_and_csv_export(s):
    p = s.register()
    tids = [x["trial_id"] for x in p["schedule"]]
    for tid in tids[:2]:
        s.run(tid)
        assert s.rate(tid, p["survey_token"], comfort=5).status_code == 201
    res = s.get("/api/results").json()
    assert res["blinded"] is True and res["simulated"] is True
    assert sorted(res["variants"]) == ["A", "B", "C", "D"]  # letter codes only
    for t in tids[:2]:
        assert res["counts"]["by_variant"][s.trial(t)["variant_code"]]["rated"] == 1
    assert res["counts"]["by_state"]["rated"] == 2
    svg = s.get("/api/results/figure.svg", params={"keys": "metrics"})
    assert svg.status_code == 200 and svg.headers["content-type"].startswith("image/svg+xml")
    assert b"<svg" in svg.content[:2000]
    png = s.get("/api/results/figure.png", params={"keys": "ratings"})
    assert png.content[:8] == b"\x89PNG\r\n\x1a\n"
    pdf = s.get("/api/results/figure.pdf", params={"keys": "T_p,D_min"})
    assert pdf.content[:5] == b"%PDF-"
    assert s.get("/api/results/figure.gif").status_code == 404
    assert s.get("/api/results/figure.svg", params={"keys": "bogus"}).status_code == 422
    r = s.get("/api/export/trials.csv")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(r.text)))
    assert len(rows) == 20
    first = rows[0]
    assert first["participant_code"] == "P01" and first["order"] == "1" and first["state"] == "rated"
    assert first["variant"] == "" and first["variant_code"] in "ABCD"  # blinded
    assert first["comfort"] == "5" and float(first["D_min"]) > 0 and first["simulated"] == "1"
    assert rows[5]["state"] == "scheduled" and rows[5]["D_min"] == ""
    s.put("/api/study", {"blinded": False})
    rows = list(csv.DictReader(io.StringIO(s.get("/api/export/trials.csv").text)))
    assert rows[0]["variant"] in ("SFM", "TSFM", "PSFM", "PTSFM")
    res = s.get("/api/results").json()
    assert res["blinded"] is False and set(res["variants"]) <= {"SFM", "TSFM", "PSFM", "PTSFM"}


def test_health_status_static_and_docs(s):
    h = s.c.get("/api/health")
    assert h.status_code == 200 and h.json()["ok"] is True and h.json()["time_scale"] == 20.0
    st = s.get("/api/status").json()
    assert st["mode"] == "idle" and st["loop_alive"] is True and st["loop"]["ticks"] > 0
    r = s.c.get("/", follow_redirects=False)
    assert r.status_code in (302, 307) and r.headers["location"] == "/console.html"
    assert s.c.get("/console.html").status_code == 200
    spec = s.c.get("/openapi.json").json()
    for path in ("/api/login", "/api/study", "/api/participants", "/api/participants/{pid}",
                 "/api/trials/{tid}", "/api/trials/{tid}/arm", "/api/trials/{tid}/start",
                 "/api/trials/{tid}/abort", "/api/trials/{tid}/invalid", "/api/trials/{tid}/survey",
                 "/api/survey/current", "/api/estop", "/api/estop/clear", "/api/health", "/api/results",
                 "/api/export/trials.csv", "/api/teleop/stop"):
        assert path in spec["paths"], path
    assert s.c.get("/docs").status_code == 200


def test_viser_view_and_rerun_recorder_are_wired_as_sinks(tmp_path):
    import httpx

    with serve(tmp_path, view=True, view_port=18931, rerun=True) as s:
        url = s.get("/api/view").json()["url"]
        assert url is not None and url.startswith("http://testserver:")
        port = int(url.rsplit(":", 1)[1].strip("/"))
        assert httpx.get(f"http://127.0.0.1:{port}/", timeout=10).status_code == 200
        view = s.c.app.state.view
        assert view in s.lab.loop.sinks
        p = s.register()
        tid = p["schedule"][0]["trial_id"]
        s.run(tid)
        assert view.ticks_seen > 0
        rrd = s.data_dir / "recordings" / f"{s.lab.store.study_uid}-{tid}.rrd"  # the study id in the name
        wait_for(rrd.exists, timeout=30, what="rerun recording")
        wait_for(lambda: s.trial(tid)["has_recording"], timeout=30, what="has_recording")
        got = s.get(f"/api/trials/{tid}/recording.rrd")
        assert got.status_code == 200 and got.content == rrd.read_bytes()
        assert s.get(f"/api/trials/{p['schedule'][1]['trial_id']}/recording.rrd").status_code == 404
        # The view replays any finished trial from its saved series.
        from app.store.series import load_series
        from app.web.server import _replay_series
        replay = _replay_series(s.lab.store, tid)
        saved = load_series(s.data_dir / s.lab.store.trial(tid).series_path)
        assert replay.trial_id == tid and len(replay.frames) == len(saved["t"])
        assert _replay_series(s.lab.store, p["schedule"][1]["trial_id"]) is None
        # The view's parameter controls edit the study only while it is not frozen.
        from nav_core import Params, Variant
        assert s.lab.params_change(Variant.SFM, Params(alpha=120.0)) is False  # a trial has run
    with serve(tmp_path / "b") as s:
        assert s.get("/api/view").json() == {"url": None, "edit_url": None}
        from nav_core import Params, Variant
        assert s.lab.params_change(Variant.TSFM, Params(alpha=120.0)) is True
        assert s.get("/api/study").json()["params"]["TSFM"]["alpha"] == 120.0


def test_survey_url_reaches_the_tablet_when_serving_on_the_network(tmp_path):
    import socket

    from tests.app.apptest_support import serve as serve_
    with serve_(tmp_path, host="0.0.0.0") as s:
        c = s.c
        c.base_url = "http://127.0.0.1:8000"
        out = s.register()
        assert out["survey_url"] == f"http://{socket.gethostname()}:8000/survey.html?token={out['survey_token']}"


def test_out_of_range_ids_are_422_not_500(s):
    huge = 10**21
    for method, path in [("get", f"/api/trials/{huge}"), ("post", f"/api/trials/{huge}/abort"),
                         ("get", f"/api/participants/{huge}"), ("get", f"/api/trials?participant_id={huge}")]:
        r = getattr(s, method)(path)
        assert r.status_code == 422, (path, r.status_code, r.text)
    assert s.get("/api/trials/0").status_code == 422
    assert s.get("/api/trials/12345").status_code == 404


def test_nan_in_a_body_is_a_422_naming_the_field(s):
    # JSON has no NaN literal but Python's encoder writes one; the server must still say where.
    before = s.get("/api/study").json()
    r = s.c.put("/api/study", content='{"timeout_s": NaN}', headers={**s.h, "Content-Type": "application/json"})
    assert r.status_code == 422 and ("body", "timeout_s") in loc_fields(r), r.text
    assert s.get("/api/study").json() == before  # nothing saved is changed
