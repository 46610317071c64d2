"""Params: Table I defaults, validation naming the field, TOML round trip."""

import math
import tomllib

import pytest

from nav_core.params import Params, Variant, params_for, params_to_toml

TABLE_I = dict(mass=20.0, inertia=1.0, torque_arm=0.5, tau_d=0.3, alpha=183.5, beta=1.9,
               sigma=140.0, t_cr=2.5, beta_t=0.2, alpha_b=300.0, beta_b=0.5, v_max=2.0)


def test_defaults_are_table_one():
    p = Params()
    for name, value in TABLE_I.items():
        assert getattr(p, name) == value, name
    assert params_for(Variant.PSFM).t_h == 2.0 and params_for(Variant.PTSFM).t_h == 2.0
    assert params_for(Variant.SFM).t_h == 0.0 and params_for(Variant.TSFM).t_h == 0.0
    assert math.isinf(p.force_cap)
    assert (p.v_limit, p.omega_limit, p.v_min) == (3.0, 2.52, 0.0)


def test_variant_from_string():
    assert Variant("PTSFM") is Variant.PTSFM
    assert Variant.PTSFM.uses_pttc and Variant.PTSFM.predictive
    assert not Variant.SFM.uses_pttc and not Variant.SFM.predictive
    with pytest.raises(ValueError):
        Variant("XSFM")


@pytest.mark.parametrize("field,value", [
    ("mass", 0.0), ("beta", -1.0), ("sigma", float("nan")), ("t_h", -0.5),
    ("weighting", "cubic"), ("quad_nodes", 1), ("v_max", 5.0), ("tau_d", "fast"),
    ("v_limit", float("inf")), ("mass", float("inf")), ("alpha", float("-inf")), ("force_cap", float("-inf")),
])
def test_invalid_values_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        Params(**{field: value})


def test_toml_round_trip_and_unknown_keys():
    p = Params(alpha=100.0, weighting="decay", force_cap=500.0)
    text = params_to_toml(p, Variant.PSFM)
    back = Params.from_mapping(tomllib.loads(text))
    assert back == p
    assert Params.from_mapping(tomllib.loads(params_to_toml(Params()))) == Params()
    with pytest.raises(ValueError, match="bogus"):
        Params.from_mapping({"bogus": 1.0})
