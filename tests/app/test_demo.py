"""`pedsafe demo`: a small simulated campaign through the live state machine and file format."""

from __future__ import annotations

import csv
import io

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from app.cli import main
from app.commands.demo import simulated_ratings
from app.store.repository import Store
from app.store.series import load_series
from tests.app.apptest_support import serve


def test_demo_fills_a_simulated_study(tmp_path, capsys):
    data = tmp_path / "demo"
    assert main(["demo", "--data", str(data), "--participants", "2", "--repeats", "1", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "8 SIMULATED trials" in out
    store = Store.open(data)
    try:
        assert store.study()["simulated"] is True
        people = store.participants()
        assert [p.code for p in people] == ["SIM-01", "SIM-02"] and all(p.simulated for p in people)
        trials = store.trials()
        assert len(trials) == 8 and {t.state for t in trials} == {"rated"}
        assert all(t.simulated and t.metrics and t.metrics_error is None for t in trials)
        assert all(1 <= v <= 5 for t in trials for v in t.ratings.values())
        # Same schedule as a live study: each participant's round is a Williams row.
        assert [t.variant for t in trials[:4]] != [t.variant for t in trials[4:]]
        s = load_series(data / trials[0].series_path)
        assert s["meta"]["simulated"] is True and s["ped_xy"].ndim == 3
        d = np.hypot(*(s["robot_xy"] - s["ped_xy"][:, 0]).T)
        assert trials[0].metrics["D_min"] <= d.min() + 1e-9
        kinds = [e["kind"] for e in store.events(trials[0].id)]
        assert kinds == ["arm", "start", "finish", "rate"]
    finally:
        store.close()
    assert main(["demo", "--data", str(data)]) == 2
    assert "already holds a study" in capsys.readouterr().err


def test_demo_study_is_labelled_simulated_in_results_and_csv(tmp_path):
    data = tmp_path / "x"
    assert main(["demo", "--data", str(data / "data"), "--participants", "1", "--repeats", "1",
                 "--workers", "1"]) == 0
    with serve(data) as s:
        assert s.get("/api/results").json()["simulated"] is True
        assert s.get("/api/study").json()["simulated"] is True
        r = s.get("/api/export/trials.csv")
        assert "simulated" in r.headers["content-disposition"]
        rows = list(csv.DictReader(io.StringIO(r.text)))
        assert len(rows) == 4 and {row["simulated"] for row in rows} == {"1"}


@settings(max_examples=200, deadline=None)
@given(st.floats(0, 5), st.floats(0, 50), st.floats(0, 3), st.floats(-2, 2), st.integers(0, 2**32 - 1))
def test_simulated_ratings_are_likert_items(d_min, rho, v_vic, leniency, seed):
    r = simulated_ratings({"D_min": d_min, "rho_max": rho, "v_vic": v_vic}, leniency,
                          np.random.default_rng(seed))
    assert set(r) == {"comfort", "smoothness", "distance", "speed"}
    assert all(isinstance(v, int) and 1 <= v <= 5 for v in r.values())


def test_simulated_ratings_follow_distance():
    rng = np.random.default_rng(0)
    near = [simulated_ratings({"D_min": 0.5}, 0.0, rng)["distance"] for _ in range(400)]
    far = [simulated_ratings({"D_min": 1.6}, 0.0, rng)["distance"] for _ in range(400)]
    assert np.mean(far) > np.mean(near) + 1.0
