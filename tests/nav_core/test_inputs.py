"""The navigator's input rule (nav_core.inputs): unseen pedestrians are marked with
``ped_seen``; any other non-finite input is refused, naming the argument and the row."""

import math
import re

import numpy as np
import pytest

from nav_core import RobotState, Variant, navigate, navigate_batch, params_for

WALLS = np.array([[[-50.0, -1.6], [50.0, -1.6]], [[-50.0, 1.6], [50.0, 1.6]]])
STATE = RobotState(1.0, 0.2, 0.1, 1.2, 0.05)
PEDS = np.array([[8.0, -0.3], [12.0, 0.5], [5.0, 1.0]])
VELS = np.array([[-1.3, 0.0], [-1.0, 0.1], [0.2, -0.4]])
GOAL = np.array([30.0, 0.0])


def call(**changes):
    args = dict(state=STATE, ped_pos=PEDS, ped_vel=VELS, walls=WALLS, goal=GOAL,
                params=params_for(Variant.PTSFM), variant=Variant.PTSFM)
    args.update(changes)
    return navigate(**args)


def with_nan(a, index):
    a = np.array(a, dtype=float)
    a[index] = math.nan
    return a


@pytest.mark.parametrize("field,value,named", [
    ("ped_pos", with_nan(PEDS, (1, 0)), "ped_pos[1]"),
    ("ped_pos", np.where(np.arange(3)[:, None] == 2, np.inf, PEDS), "ped_pos[2]"),
    ("ped_vel", with_nan(VELS, (0, 1)), "ped_vel[0]"),
    ("walls", with_nan(WALLS, (1, 0, 1)), "walls[1]"),
    ("goal", [math.nan, 0.0], "goal"),
    ("state", RobotState(1.0, math.nan), "state.y"),
    ("state", RobotState(1.0, 0.0, 0.0, math.inf), "state.v"),
])
def test_each_non_finite_input_is_refused_naming_the_argument_and_row(field, value, named):
    with pytest.raises(ValueError, match="^" + re.escape(named) + ": not finite"):
        call(**{field: value})


def test_a_nan_in_an_unseen_row_is_not_an_error_but_a_nan_in_a_seen_row_still_is():
    seen = np.array([True, False, True])
    call(ped_pos=with_nan(PEDS, (1, 0)), ped_vel=with_nan(VELS, (1, 1)), ped_seen=seen)
    # The row named is the caller's index (2), not its index among the seen ones (1).
    with pytest.raises(ValueError, match=r"^ped_pos\[2\]: not finite"):
        call(ped_pos=with_nan(PEDS, (2, 1)), ped_seen=seen)


@pytest.mark.parametrize("variant", list(Variant))
def test_masked_pedestrians_give_the_command_of_leaving_them_out(variant):
    params = params_for(variant)
    seen = np.array([True, False, True])
    masked = call(ped_pos=with_nan(PEDS, (1, 0)), ped_seen=seen, params=params, variant=variant)
    left_out = call(ped_pos=PEDS[seen], ped_vel=VELS[seen], params=params, variant=variant)
    everyone = call(params=params, variant=variant)
    assert (masked.v_cmd, masked.omega_cmd) == (left_out.v_cmd, left_out.omega_cmd)
    assert masked.s == left_out.s
    np.testing.assert_array_equal(masked.force, left_out.force)
    # Rows stay aligned with the caller's: the unseen row has no force and no PTTC.
    assert masked.f_soc.shape == (3, 2) and masked.pttc.shape == (3,)
    np.testing.assert_array_equal(masked.f_soc[1], [0.0, 0.0])
    assert masked.pttc[1] == math.inf
    np.testing.assert_array_equal(masked.f_soc[seen], left_out.f_soc)
    # ... and the pedestrian that was left out mattered (the test could fail).
    assert everyone.s != left_out.s


def test_ped_seen_must_be_booleans_of_the_pedestrians_shape():
    with pytest.raises(ValueError, match=r"^ped_seen: expected booleans"):
        call(ped_seen=np.array([1, 0, 1]))
    with pytest.raises(ValueError, match=r"^ped_seen: expected shape \(3,\)"):
        call(ped_seen=np.array([True, False]))


def batch_args(b=3):
    rows = [RobotState(1.0 + i, 0.2 - 0.1 * i, 0.1, 1.2, 0.05) for i in range(b)]
    state = tuple(np.array([getattr(r, k) for r in rows]) for k in ("x", "y", "theta", "v", "omega"))
    return state, np.stack([PEDS] * b), np.stack([VELS] * b), WALLS, np.stack([GOAL] * b)


@pytest.mark.parametrize("where,named", [
    ("x", "x[1]"), ("ped_pos", "ped_pos[2, 1]"), ("ped_vel", "ped_vel[0, 2]"),
    ("walls", "walls[0]"), ("goal", "goal[1]"),
])
def test_the_batch_path_refuses_non_finite_inputs_naming_robot_and_row(where, named):
    state, pos, vel, walls, goal = batch_args()
    if where == "x":
        state = (with_nan(state[0], 1),) + state[1:]
    pos = with_nan(pos, (2, 1, 0)) if where == "ped_pos" else pos
    vel = with_nan(vel, (0, 2, 1)) if where == "ped_vel" else vel
    walls = with_nan(walls, (0, 1, 1)) if where == "walls" else walls
    goal = with_nan(goal, (1, 0)) if where == "goal" else goal
    p = params_for(Variant.TSFM)
    with pytest.raises(ValueError, match="^" + re.escape(named) + ": not finite"):
        navigate_batch(*state, pos, vel, walls, goal, p, Variant.TSFM)


@pytest.mark.parametrize("variant", list(Variant))
def test_batch_masking_equals_one_robot_at_a_time_with_the_rows_left_out(variant):
    params = params_for(variant)
    state, pos, vel, walls, goal = batch_args()
    seen = np.array([[True, False, True], [True, True, True], [False, False, True]])
    pos = np.where(seen[..., None], pos, math.nan)
    out = navigate_batch(*state, pos, vel, walls, goal, params, variant, ped_seen=seen)
    for b in range(3):
        one = navigate(RobotState(*(s[b] for s in state)), PEDS[seen[b]], VELS[seen[b]], WALLS,
                       GOAL, params, variant)
        np.testing.assert_allclose([out.v_cmd[b], out.omega_cmd[b], out.s[b]],
                                   [one.v_cmd, one.omega_cmd, one.s], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out.f_soc[b][seen[b]], one.f_soc, rtol=1e-12, atol=1e-12)
        assert np.all(out.f_soc[b][~seen[b]] == 0.0) and np.all(out.pttc[b][~seen[b]] == np.inf)
