"""GET /api/results's analysis, GET /api/export/analysis.{json,csv,tex} and the analysis
figures, on a live app with a real SQLite file (blinded, then unblinded)."""

from __future__ import annotations

import csv
import io
import json

from tests.app.apptest_support import serve


def test_results_carry_the_analysis_and_the_exports_follow_blinding(tmp_path):
    with serve(tmp_path) as s:
        empty = s.get("/api/results").json()
        assert empty["analysis"]["participants"] == [] and empty["analysis"]["paired"] == []
        p = s.register()
        tids = [x["trial_id"] for x in p["schedule"]]
        for tid in tids[:4]:
            s.run(tid)
            assert s.rate(tid, p["survey_token"], comfort=4).status_code == 201
        res = s.get("/api/results").json()
        # The old fields stay; Table II is labelled as the paper's pooled analysis.
        assert {"variants", "summaries", "table2", "cronbach_alpha", "correlations", "counts"} <= set(res)
        assert res["table2"]["label"] == "as in the paper (trials pooled)"
        a = res["analysis"]
        assert a["blinded"] and set(a["variants"]) == set("ABCD") and a["simulated"]
        assert a["participants"] == ["P01"]
        assert all(t["p"] is None and "participants" in t["reason"] for t in a["paired"])
        assert "blinded" in a["factorial"]["T_p"]["reason"]
        assert sum(a["likert"]["comfort"][v][3] for v in a["variants"]) == 4  # four answers of 4

        r = s.get("/api/export/analysis.json")
        assert r.status_code == 200 and r.headers["content-type"].startswith("application/json")
        assert json.loads(r.text) == a
        r = s.get("/api/export/analysis.csv")
        assert r.headers["content-type"].startswith("text/csv")
        rows = list(csv.DictReader(io.StringIO(r.text)))
        assert {row["a"] for row in rows if row["section"] == "wilcoxon_signed_rank"} <= set("ABCD")
        assert "simulated" in r.headers["content-disposition"]
        assert r"\begin{tabular}" in s.get("/api/export/analysis.tex").text
        assert s.get("/api/export/analysis.xlsx").status_code == 404
        for kind in ("participants", "interaction", "likert"):
            svg = s.get(f"/api/results/figure/{kind}.svg")
            assert svg.status_code == 200 and b"<svg" in svg.content[:2000]
        assert s.get("/api/results/figure/violin.svg").status_code == 404

        r = s.get("/api/results", params={"pairs": "SFM:PTSFM"})  # names are unknown while blinded
        assert r.status_code == 422 and "pairs" in r.text and "SFM" in r.text
        assert s.get("/api/results", params={"pairs": "A-B"}).status_code == 422
        s.put("/api/study", {"blinded": False})
        a = s.get("/api/results", params={"pairs": "SFM:PTSFM"}).json()["analysis"]
        assert ("SFM", "PTSFM", "asked") in {(t["a"], t["b"], t["factor"]) for t in a["paired"]}
        a = s.get("/api/results").json()["analysis"]
        assert not a["blinded"] and set(a["variants"]) <= {"SFM", "TSFM", "PSFM", "PTSFM"}
        text = s.get("/api/export/analysis.csv").text
        assert any(v in text for v in ("SFM", "TSFM", "PSFM", "PTSFM"))
