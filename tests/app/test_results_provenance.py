"""The results say what their trials are (issue 14 item 8): people who rated a simulated
robot (the emulator, here the simulator flagged as it) are not "simulated participants",
and a real study's statistics leave simulated trials out unless asked to keep them."""

from __future__ import annotations

from apptest_support import ProbedSimLink, serve


class EmulatorLikeLink(ProbedSimLink):
    """The simulator with the emulator's flag (ZenohLink.simulated: pedsafe emulate's token)."""

    simulated = True


def test_people_on_a_simulated_robot_are_labelled_so_and_a_real_study_leaves_them_out(tmp_path):
    link = EmulatorLikeLink("facing", seed=0, time_scale=20.0)
    with serve(tmp_path, link=link) as s:
        p = s.register("P01")
        tid = p["schedule"][0]["trial_id"]
        t = s.run(tid)
        assert t["simulated"] is True and t["metrics"]["passed"] is True
        assert s.rate(tid, p["survey_token"]).status_code == 201  # a person, on the tablet

        # While the emulator is the robot, the study counts as simulated: kept by default.
        res = s.get("/api/results").json()
        assert res["provenance"] == {"simulated_people": 0, "simulated_robot": 1, "real": 0, "withdrawn": 0,
                                     "exclude_simulated": False, "default_exclude": False}
        assert res["counts"]["rated_complete"] == 1 and res["simulated"] is True

        # The real robot now: a real study, whose statistics leave the emulator's trial out ...
        link.simulated = False
        res = s.get("/api/results").json()
        assert res["provenance"]["default_exclude"] is True and res["provenance"]["exclude_simulated"] is True
        assert res["counts"]["trials"] == 19  # the other 19 scheduled trials of P01
        assert res["counts"]["rated_complete"] == 0 and res["simulated"] is False
        # ... unless asked to keep it; and the figures follow the same choice.
        res = s.get("/api/results", params={"exclude_simulated": "true"}).json()
        assert res["counts"]["rated_complete"] == 0
        kept = s.get("/api/results", params={"exclude_simulated": "false"}).json()
        assert kept["counts"]["rated_complete"] == 1 and kept["provenance"]["simulated_robot"] == 1
        fig = s.get("/api/results/figure.svg", params={"keys": "ratings", "exclude_simulated": "false"})
        assert fig.status_code == 200
        # The analysis export follows the page: the emulator's trial out by default, in when asked.
        out = s.get("/api/export/analysis.json")
        assert out.status_code == 200 and out.json()["simulated"] is False
        assert "simulated" not in out.headers["content-disposition"]
        kept = s.get("/api/export/analysis.json", params={"exclude_simulated": "false"})
        assert kept.json()["simulated"] is True and "-simulated" in kept.headers["content-disposition"]
        bad = s.get("/api/results", params={"exclude_simulated": "maybe"})
        assert bad.status_code == 422 and "exclude_simulated" in bad.text
