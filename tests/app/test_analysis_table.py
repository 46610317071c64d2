"""The tidy trial table and `pedsafe analyze`: bad tables are one line naming the column or
row (exit 2); the console's export (blinded and not) and a campaign's output analyse."""

from __future__ import annotations

import csv
import io
import json

import pytest

from app.analysis.tidy import TableError, from_records
from app.cli import main
from tests.app.analysis_support import records, write_csv


def one_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


@pytest.mark.parametrize("edit, needle", [
    (lambda rows: [{k: v for k, v in r.items() if k != "round"} for r in rows], "column round: missing"),
    (lambda rows: [{("who" if k == "participant" else k): v for k, v in r.items()} for r in rows],
     "column participant: missing"),
    (lambda rows: [{**r, "variant": "XSFM"} if i == 4 else r for i, r in enumerate(rows)],
     "row 5, column variant: unknown variant 'XSFM'"),
    (lambda rows: [{**r, "comfort": 6} if i == 2 else r for i, r in enumerate(rows)],
     "row 3, column comfort: rating 6"),
    (lambda rows: [{**r, "speed": "2.5"} if i == 0 else r for i, r in enumerate(rows)],
     "row 1, column speed: rating 2.5 is not a whole number in 1–5"),
    (lambda rows: [{**r, "T_p": "fast"} if i == 7 else r for i, r in enumerate(rows)],
     "row 8, column T_p: not a number"),
    (lambda rows: [{**r, "variant": "B"} if i == 1 else r for i, r in enumerate(rows)],
     "mixes variant names and blinding letters"),
    (lambda rows: [{**r, "order": 1} if i == 1 else r for i, r in enumerate(rows)],
     "row 2, column order"),
])
def test_a_bad_table_is_refused_naming_the_column_or_row(tmp_path, capsys, edit, needle):
    rows = edit(records(participants=3, repeats=1))
    with pytest.raises(TableError, match=needle.replace("(", r"\(")):
        from_records(rows)
    path = write_csv(tmp_path / "bad.csv", rows)
    assert main(["analyze", str(path)]) == 2
    err = one_error(capsys)
    assert needle in err and str(path) in err


def test_an_empty_or_headless_file_exits_2_with_one_line(tmp_path, capsys):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    assert main(["analyze", str(empty)]) == 2
    assert "the file is empty" in one_error(capsys)
    header = tmp_path / "header.csv"
    header.write_text("participant,order,round,variant,T_p\n")
    assert main(["analyze", str(header)]) == 2
    assert "empty (no data rows)" in one_error(capsys)
    assert main(["analyze", str(tmp_path / "missing.csv")]) == 2
    assert "no such file" in one_error(capsys)
    good = write_csv(tmp_path / "good.csv", records(participants=3, repeats=1))
    assert main(["analyze", str(good), "--pair", "SFM-PTSFM"]) == 2
    assert "--pair: expected A:B" in one_error(capsys)
    assert main(["analyze", str(good), "--pair", "SFM:XYZ"]) == 2
    assert "XYZ" in one_error(capsys)


def test_position_in_round_and_counting_rules_follow_the_schedule():
    rows = records(participants=2, repeats=2)
    rows[1] = {**rows[1], "state": "aborted"}
    rows[2] = {**rows[2], "state": "finished", "comfort": "", "smoothness": "", "distance": "", "speed": ""}
    t = from_records(rows)
    f = t.frame
    assert len(f) == len(rows) - 1  # the aborted trial does not count
    s1 = f[f.participant == "S01"]
    assert list(s1.position[:3]) == [1, 3, 4]  # positions as scheduled, the aborted one at 2
    assert s1.iloc[1]["previous"] == rows[1]["variant"]  # ... still primes the next trial
    assert f.loc[(f.participant == "S01") & (f.order == 3), "comfort"].isna().all()


def test_analyze_writes_a_report_with_figures_and_exports(tmp_path, capsys):
    src = write_csv(tmp_path / "trials.csv", records(participants=4, repeats=1))
    out = tmp_path / "report"
    assert main(["analyze", str(src), "--out", str(out), "--format", "html", "--pair", "SFM:PTSFM"]) == 0
    assert "report →" in capsys.readouterr().out
    page = (out / "report.html").read_text()
    assert "Table II as in the paper (trials pooled)" in page and "Wilcoxon" in page
    for name in ("fig-participants.png", "fig-interaction.png", "fig-likert.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f'src="{name}"' in page
    a = json.loads((out / "analysis.json").read_text())
    assert ("SFM", "PTSFM") in {(t["a"], t["b"]) for t in a["paired"]}
    rows = list(csv.DictReader(io.StringIO((out / "analysis.csv").read_text())))
    assert {r["section"] for r in rows} >= {"wilcoxon_signed_rank", "friedman", "factorial", "icc"}
    assert r"\begin{tabular}" in (out / "analysis.tex").read_text()
    assert main(["analyze", str(src), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["participants"] == ["S01", "S02", "S03", "S04"]


def test_analyze_reads_the_consoles_blinded_and_unblinded_exports(tmp_path, capsys):
    from tests.app.apptest_support import serve

    with serve(tmp_path / "srv") as s:
        p = s.register()
        tids = [x["trial_id"] for x in p["schedule"]]
        for tid in tids[:3]:
            s.run(tid)
            assert s.rate(tid, p["survey_token"], comfort=4).status_code == 201
        blinded = tmp_path / "blinded.csv"
        blinded.write_text(s.get("/api/export/trials.csv").text)
        s.put("/api/study", {"blinded": False})
        named = tmp_path / "named.csv"
        named.write_text(s.get("/api/export/trials.csv").text)
    assert main(["analyze", str(blinded), "--json"]) == 0
    a = json.loads(capsys.readouterr().out)
    assert a["blinded"] and set(a["variants"]) <= set("ABCD") and a["simulated"]
    assert all(t["reason"] for t in a["paired"])  # one participant: reasons, not errors
    assert main(["analyze", str(named), "--json"]) == 0
    a = json.loads(capsys.readouterr().out)
    assert not a["blinded"] and set(a["variants"]) <= {"SFM", "TSFM", "PSFM", "PTSFM"}
    assert "at least 3 participants" in a["factorial"]["T_p"]["reason"]


def test_campaign_writes_the_analysis_and_analyze_reads_its_trials(tmp_path, capsys):
    out = tmp_path / "camp"
    assert main(["campaign", "--participants", "3", "--repeats", "1", "--workers", "1",
                 "--out", str(out)]) == 0
    assert "report.md" in capsys.readouterr().out
    md = (out / "report.md").read_text()
    assert "SIMULATED DATA" in md and "2×2 factorial model" in md
    a = json.loads((out / "analysis.json").read_text())
    assert a["simulated"] and len(a["participants"]) == 3 and a["likert"] == {}
    assert main(["analyze", str(out / "trials.csv"), "--json"]) == 0
    b = json.loads(capsys.readouterr().out)
    assert [t["p"] for t in b["paired"]] == [t["p"] for t in a["paired"]]
