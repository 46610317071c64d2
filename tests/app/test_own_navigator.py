"""A researcher's own navigator in the console's study: one more variant, blinded and scored
like the paper's four, through create_app (TestClient) with the real SimLink and SQLite."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from tests.app.apptest_support import serve

SPEC = "nav_core.examples.velocity_obstacle:VelocityObstacle"


@pytest.fixture
def s(tmp_path):
    with serve(tmp_path) as srv:
        yield srv


def test_a_study_navigator_is_validated_by_name_and_spec(s):
    cases = [({"navigators": {"VO": "nav_core.params:Params"}},
              "navigators.VO: nav_core.params:Params is not a Navigator"),
             ({"navigators": {"VO": "nav_core.nope:X"}}, "navigators.VO: cannot import 'nav_core.nope'"),
             ({"navigators": {"SFM": SPEC}}, "navigators.SFM: a name of 1-16"),
             ({"navigators": {"VO": SPEC}, "variants": ["SFM", "VO"], "params": {"VO": {"alpha": 1.0}}},
              "params.VO: a navigator of your own takes no parameters")]
    for body, detail in cases:
        r = s.put("/api/study", body)
        assert r.status_code == 422 and r.json()["detail"].startswith(detail), r.json()
    r = s.put("/api/study", {"navigators": {"VO": "not a spec"}})
    assert r.status_code == 422 and ("body", "navigators", "VO") in [tuple(e["loc"]) for e in r.json()["detail"]]
    assert s.get("/api/study").json()["navigators"] == {}  # nothing saved by a refused update


def test_taking_a_variant_out_with_the_others_params_saves_as_the_console_form_sends_it(s):
    params = s.get("/api/study").json()["params"]
    body = {"variants": ["SFM", "TSFM", "PTSFM"], "params": {v: params[v] for v in ("SFM", "TSFM", "PTSFM")}}
    r = s.put("/api/study", body)  # was 422 "params.PSFM: not one of the study's variants"
    assert r.status_code == 200 and sorted(r.json()["params"]) == ["PTSFM", "SFM", "TSFM"]
    r = s.put("/api/study", {"params": {"PSFM": {"alpha": 1.0}}})
    assert r.status_code == 422 and r.json()["detail"].startswith("params.PSFM: not one of the study's variants")


def test_your_navigator_runs_blinded_and_scored_in_a_console_study(s):
    r = s.put("/api/study", {"navigators": {"VO": SPEC}, "variants": ["SFM", "VO"], "repeats": 1})
    assert r.status_code == 200, r.text
    st = r.json()
    assert st["variants"] == ["SFM", "VO"] and st["navigators"] == {"VO": SPEC}
    assert st["blinded"] and st["codes"] is None and st["letters"] == ["A", "B"]
    assert "VO" not in st["params"]

    p = s.register()
    tids = [x["trial_id"] for x in p["schedule"]]
    assert len(tids) == 2
    done = {}
    for tid in tids:
        t = s.run(tid)
        assert t["end_reason"] == "goal" and t["variant"] is None and t["variant_code"] in "AB"
        assert t["metrics"]["D_min"] > 0.6 and t["metrics"]["passed"] is True  # scored like the four
        z = np.load(io.BytesIO(s.get(f"/api/trials/{tid}/series.npz").content))
        meta = json.loads(str(z["meta"]))
        assert meta["variant"] is None and meta["params"] is None  # the file does not tell while blinded
        done[tid] = z
        assert s.rate(tid, p["survey_token"]).status_code == 201
    res = s.get("/api/results").json()
    assert sorted(res["variants"]) == ["A", "B"]

    st = s.put("/api/study", {"blinded": False}).json()
    by_variant = {s.trial(tid)["variant"]: tid for tid in tids}
    assert set(by_variant) == {"SFM", "VO"}
    assert st["codes"]["VO"] == s.trial(by_variant["VO"])["variant_code"]
    # The loop really stepped the velocity obstacle: it reports no desired force, SFM does.
    assert np.all(done[by_variant["VO"]]["f_des"] == 0.0)
    assert np.abs(done[by_variant["SFM"]]["f_des"]).max() > 1.0
    r = s.get("/api/results")
    assert r.status_code == 200, r.text
    res = r.json()
    assert set(res["variants"]) == {"SFM", "VO"}
    assert res["counts"]["by_variant"]["VO"] == {"trials": 1, "with_metrics": 1, "rated": 1}
    # The repeated-measures model is the paper's 2×2: the VO is in the summaries, not in it.
    assert "VO" not in json.dumps(res["analysis"])
