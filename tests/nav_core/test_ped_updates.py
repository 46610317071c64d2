"""Pedestrian updates merge: setting one trait (or model constant) keeps the others."""

import numpy as np
import pytest

from nav_core.pedestrian import DEFAULT_MODEL, PedestrianTraits, PedModel, check_overrides, draw_traits, stack_traits
from nav_core.scenarios import make_scenario
from nav_core.sim import run_trial, scenario_traits, trial_streams


def test_a_trait_mapping_sets_that_trait_and_keeps_the_drawn_others():
    scenario = make_scenario("crowd", 0, n_peds=4)
    drawn = stack_traits(draw_traits(trial_streams(7)[0], 4), 4)
    merged = scenario_traits(scenario, {"desired_speed": 1.05}, trial_streams(7)[0])
    np.testing.assert_array_equal(merged.desired_speed, [1.05] * 4)
    for name in ("relaxation_time", "reaction_range", "reaction_time", "clearance", "side"):
        np.testing.assert_array_equal(getattr(merged, name), getattr(drawn, name))
    # The drawn values are not the defaults (so keeping them is not an accident).
    assert not np.all(drawn.clearance == PedestrianTraits().clearance)


def test_a_trait_set_for_a_trial_keeps_the_seeds_other_traits_in_the_run():
    plain = run_trial("facing", "SFM", seed=3, metrics=False)
    slower = run_trial("facing", "SFM", traits={"desired_speed": 1.0}, seed=3, metrics=False)
    reference = run_trial("facing", "SFM", seed=3, metrics=False,
                          traits=draw_traits(trial_streams(3)[0]).replace(desired_speed=1.0))
    np.testing.assert_array_equal(slower.ped_pos, reference.ped_pos)
    assert not np.array_equal(slower.ped_pos, plain.ped_pos)


def test_replace_on_one_participant_and_on_arrays_merges():
    t = PedestrianTraits(desired_speed=1.2, clearance=1.25, side=1)
    assert t.replace(reaction_time=3.5) == PedestrianTraits(1.2, 0.5, 11.0, 3.5, 1.25, 1)
    arrays = stack_traits([t, t.replace(side=-1)], 2).replace(clearance=0.95)
    np.testing.assert_array_equal(arrays.clearance, [0.95, 0.95])
    np.testing.assert_array_equal(arrays.side, [1, -1])


def test_model_constants_merge_onto_the_base_and_unknown_ones_are_named():
    m = PedModel.from_mapping({"noise": 0.0}, PedModel(anticipation=False))
    assert m.noise == 0.0 and m.anticipation is False and m.radius == DEFAULT_MODEL.radius
    with pytest.raises(ValueError, match="unknown model constant.*: nosie"):
        PedModel.from_mapping({"nosie": 0.0})
    with pytest.raises(ValueError, match="^radius: must be > 0"):
        PedModel.from_mapping({"radius": 0.0})


@pytest.mark.parametrize("overrides,message", [
    ({"speed": 1.0}, "unknown trait(s): speed"),
    ({"side": 0}, "side: must be -1 (right) or +1 (left)"),
    ({"clearance": -1.0}, "clearance: must be a finite number > 0"),
])
def test_bad_trait_overrides_are_named(overrides, message):
    with pytest.raises(ValueError) as err:
        check_overrides(overrides)
    assert message in str(err.value)
