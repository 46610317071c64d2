"""Sweep specs and designs: bad specs fail before anything runs, naming the key; designs
have the points their definition says; the claims' margins follow their stated rules."""

import math
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

from app.analysis.campaign import participant_traits
from app.sweep.claims import CLAIMS, evaluate, rel
from app.sweep.design import build_design
from app.sweep.spec import SpecError, parse_spec, resolve
from nav_core.ped_traits import draw_traits


@pytest.mark.parametrize("doc,key", [
    ({"dimensions": {"alpah": {"range": [1, 2]}}}, "dimensions.alpah"),
    ({"dimensions": {"alpha": {"range": [3, 1]}}}, "dimensions.alpha.range"),
    ({"dimensions": {"alpha": {"range": [1, 1]}}}, "dimensions.alpha.range"),
    ({"dimensions": {"alpha": {"range": ["a", 2]}}}, "dimensions.alpha.range"),
    ({"dimensions": {"alpha": {"values": []}}}, "dimensions.alpha.values"),
    ({"dimensions": {"alpha": {"values": [1, "x"]}}}, "dimensions.alpha.values.1"),
    ({"dimensions": {"weighting": {"range": [0, 1]}}}, "dimensions.weighting.range"),
    ({"dimensions": {"PTSFM.t_crr": {"range": [1, 2]}}}, "dimensions.PTSFM.t_crr"),
    ({"dimensions": {"ped.a_robbot": {"range": [1, 2]}}}, "dimensions.ped.a_robbot"),
    ({"dimensions": {"traits.speed": {"range": [1, 2]}}}, "dimensions.traits.speed"),
    ({"dimensions": {"traits.relaxation_time": {"range": [0.05, 0.5]}}},
     "dimensions.traits.relaxation_time"),
    ({"dimensions": {"beta": {"range": [-1, 2]}}}, "dimensions.beta"),
    ({"dimensions": {"alpha": {"range": [1, 2], "step": 1}}}, "dimensions.alpha.step"),
    ({"dimensions": {"scenario": {"values": ["facing", "moon"]}}}, "dimensions.scenario.values.1"),
    ({"sweep": {"points": 6}}, "sweep.points"),
    ({"sweep": {"participants": "ten"}}, "sweep.participants"),
    ({"sweep": {"repeats": 0}}, "sweep.repeats"),
    ({"sweep": {"design": "factorial"}}, "sweep.design"),
    ({"sweep": {"variants": ["SFM", "XSFM"]}}, "sweep.variants.1"),
    ({"sweep": {"pedestrain": "helbing"}}, "sweep.pedestrain"),
    ({"params": {"v_max": 9.0}}, "params"),
    ({"params": {"PSFM": {"sigmaa": 1.0}}}, "params.PSFM.sigmaa"),
    ({"dimension": {}}, "dimension"),
    ({"sweep": {"navigators": {"VO": "no_such_module:Thing"}}}, "sweep.navigators.VO"),
    ({"sweep": {"navigators": {"SFM": "nav_core.examples.velocity_obstacle:VelocityObstacle"}}},
     "sweep.navigators.SFM"),
    ({"sweep": {"navigators": "nav_core.examples.velocity_obstacle:VelocityObstacle"}}, "sweep.navigators"),
    ({"sweep": {"sensing": "telepathy"}}, "sweep.sensing"),
    ({"sweep": {"base": "hovercraft"}}, "sweep.base"),
])
def test_a_bad_spec_is_refused_naming_its_key(doc, key):
    with pytest.raises(SpecError) as info:
        parse_spec(doc)
    assert str(info.value).startswith(key), str(info.value)


def test_the_cli_refuses_a_bad_spec_in_one_line_before_creating_anything(tmp_path):
    spec = tmp_path / "bad.toml"
    spec.write_text("[dimensions]\nalpha = { range = [300.0, 100.0] }\n")
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "app.cli", "sweep", str(spec), "--out", str(out)],
                          check=False, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "dimensions.alpha.range" in proc.stderr
    assert not out.exists()


def test_the_grid_is_the_full_factorial_of_the_levels():
    spec = parse_spec({"sweep": {"design": "grid", "levels": 3}, "dimensions": {
        "alpha": {"range": [100.0, 300.0]}, "pedestrian": {"values": ["helbing", "oblivious"]}}})
    points = build_design(spec)
    assert len(points) == 6
    assert sorted({p.as_dict()["alpha"] for p in points}) == [100.0, 200.0, 300.0]
    assert len({p.values for p in points}) == 6


def test_the_sobol_design_is_saltellis_a_b_and_ab_blocks():
    spec = parse_spec({"sweep": {"design": "sobol", "points": 4}, "dimensions": {
        "alpha": {"range": [100.0, 300.0]}, "t_cr": {"range": [1.0, 4.0], "log": True}}})
    points = build_design(spec)
    assert len(points) == 4 * (2 + 2)
    by = {(p.block, p.base): p.as_dict() for p in points}
    for j in range(4):
        a, b = by[("A", j)], by[("B", j)]
        assert by[("AB0", j)] == {"alpha": b["alpha"], "t_cr": a["t_cr"]}
        assert by[("AB1", j)] == {"alpha": a["alpha"], "t_cr": b["t_cr"]}
        assert 1.0 <= a["t_cr"] <= 4.0 and 100.0 <= a["alpha"] <= 300.0


def test_random_and_lhs_designs_fill_the_range_and_are_seeded():
    for design in ("random", "lhs"):
        doc = {"sweep": {"design": design, "points": 8, "seed": 5},
               "dimensions": {"quad_nodes": {"range": [8, 32]}}}
        values = [p.as_dict()["quad_nodes"] for p in build_design(parse_spec(doc))]
        assert all(isinstance(v, int) and 8 <= v <= 32 for v in values)
        assert values == [p.as_dict()["quad_nodes"] for p in build_design(parse_spec(doc))]
    lhs = parse_spec({"sweep": {"design": "lhs", "points": 8},
                      "dimensions": {"alpha": {"range": [0.0, 8.0]}}})
    # A Latin hypercube puts exactly one point in each of the 8 equal strata.
    assert sorted(int(p.as_dict()["alpha"]) for p in build_design(lhs)) == list(range(8))


def test_a_design_point_sets_params_per_variant_and_the_pedestrian():
    spec = parse_spec({"params": {"v_max": 1.5, "PTSFM": {"t_cr": 3.0}},
                       "dimensions": {"PSFM.alpha": {"range": [50.0, 60.0]}}})
    cfg = resolve(spec, {"PSFM.alpha": 55.0, "pedestrian": "oblivious", "ped.noise": 0.0})
    assert cfg.params_of("PSFM").alpha == 55.0 and cfg.params_of("SFM").alpha == 183.5
    assert cfg.params_of("PTSFM").t_cr == 3.0 and cfg.params_of("TSFM").t_cr == 2.5
    assert {cfg.params_of(v).v_max for v in ("SFM", "TSFM", "PSFM", "PTSFM")} == {1.5}
    assert cfg.model.anticipation is False and cfg.model.a_robot == 0.0
    assert cfg.model.noise == 0.0


def test_trait_centres_shift_the_same_draws_and_defaults_draw_as_the_campaign():
    assert draw_traits(np.random.default_rng([4, 2, 0xBEEF])) == participant_traits(4, 2)
    base = draw_traits(np.random.default_rng(7))
    moved = draw_traits(np.random.default_rng(7), centre={"reaction_range": 6.0,
                                                          "clearance": 1.5})
    assert moved.reaction_range == pytest.approx(base.reaction_range - 5.0)
    assert moved.clearance == pytest.approx(base.clearance + 0.4)
    assert moved.relaxation_time == base.relaxation_time
    sides = [draw_traits(np.random.default_rng(s), p_right=0.0).side for s in range(20)]
    assert set(sides) == {1}


def _rows(medians, d_pairs):
    rows = []
    for variant, metrics in medians.items():
        rows.append({"variant": variant, **metrics, "D_min": d_pairs[0][0], "D_lat": d_pairs[0][1]})
    return rows


def test_claim_margins_follow_the_stated_rules():
    assert rel(2.0, 1.0) == 0.5 and rel(1.0, 2.0) == -0.5
    assert rel(math.inf, 3.0) == 1.0 and rel(math.inf, math.inf) == 0.0
    med = {"SFM": {"T_p": 1.0, "v_vic": 1.0, "rho_max": 2.0},
           "TSFM": {"T_p": 2.0, "v_vic": 0.5, "rho_max": 4.0},
           "PSFM": {"T_p": 1.05, "v_vic": 1.2, "rho_max": 1.0},
           "PTSFM": {"T_p": 1.5, "v_vic": 0.4, "rho_max": 4.2}}
    rng = np.random.default_rng(0)
    d_min = rng.random(8)
    d_lat = d_min + 0.3 * rng.random(8)
    rows = [{"variant": v, **med[v], "D_min": d_min[2 * i + k], "D_lat": d_lat[2 * i + k]}
            for i, v in enumerate(med) for k in range(2)]
    m = evaluate(rows)
    assert m[1] == pytest.approx((2.0 - 1.0) / 2.0)          # TSFM above SFM
    assert m[2] == pytest.approx((1.5 - 1.05) / 1.5)         # PTSFM above PSFM
    assert m[3] == pytest.approx(0.1 - 0.05 / 1.05)          # PSFM ≈ SFM: within 10 %
    assert m[4] == pytest.approx(0.1 - 0.5 / 2.0)            # PTSFM ≈ TSFM: not
    assert m[5] == pytest.approx((1.0 - 0.5) / 1.0)          # min(SFM, PSFM) vs max(TSFM, PTSFM)
    assert m[7] == pytest.approx((0.5 - 0.4) / 0.5)
    assert m[9] == pytest.approx((4.0 - 2.0) / 4.0)
    assert m[10] == pytest.approx((2.0 - 1.0) / 2.0)
    assert m[11] == pytest.approx(0.1 - 0.2 / 4.2)
    # Claim 8: Spearman's ρ is Pearson's r of the ranks.
    r = np.corrcoef(stats.rankdata(d_min), stats.rankdata(d_lat))[0, 1]
    assert m[8] == pytest.approx(r - 0.5)
    assert [c.number for c in CLAIMS] == list(range(1, 12))


def test_a_claim_needing_a_variant_not_run_is_not_evaluable():
    rows = [{"variant": "SFM", "T_p": 1.0, "v_vic": 1.0, "rho_max": 1.0, "D_min": 1.0,
             "D_lat": 1.0}]
    m = evaluate(rows)
    assert math.isnan(m[1]) and math.isnan(m[8])


def test_sobol_indices_from_the_design_match_the_closed_form_of_a_linear_function():
    from app.sweep.report import per_point, sobol_table

    spec = parse_spec({"sweep": {"design": "sobol", "points": 1024}, "dimensions": {
        "alpha": {"range": [0.0, 1.0]}, "beta": {"range": [1.0, 2.0]}}})
    rows = []
    for p in build_design(spec):
        x = p.as_dict()
        y = x["alpha"] + 2.0 * (x["beta"] - 1.0)  # Var: 1/12 and 4/12 → S = 0.2, 0.8
        row = {"point": p.index, "block": p.block, "base": p.base, **x}
        for c in CLAIMS:
            row[f"claim{c.number}_margin"] = y if c.number == 1 else float("nan")
            row[f"claim{c.number}"] = None
        rows.append(row)
    table = sobol_table(per_point(rows, spec), spec)
    assert list(table) == [1]
    s1, st = table[1]
    assert s1 == pytest.approx([0.2, 0.8], abs=0.05)
    assert st == pytest.approx([0.2, 0.8], abs=0.05)
