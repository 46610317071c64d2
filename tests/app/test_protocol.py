"""Williams design, schedules, blinding codes and the trial state machine."""

from __future__ import annotations

from collections import Counter

import pytest
from hypothesis import given
from hypothesis import strategies as st

from app.study.protocol import (
    STATES,
    TRANSITIONS,
    ProtocolError,
    assign_codes,
    counter,
    schedule_for,
    transition,
    williams_square,
)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6, 7, 8])
def test_williams_square_is_latin_and_carryover_balanced(n):
    rows = williams_square(n)
    assert len(rows) == (2 * n if n % 2 and n > 1 else n)
    for r in rows:
        assert sorted(r) == list(range(n))  # each row a permutation
    for pos in range(n):  # each column holds every treatment equally often
        col = Counter(r[pos] for r in rows)
        assert set(col) == set(range(n)) and len(set(col.values())) == 1
    pairs = Counter((r[i], r[i + 1]) for r in rows for i in range(n - 1))
    expected = {(a, b) for a in range(n) for b in range(n) if a != b}
    assert set(pairs) == expected
    assert len(set(pairs.values())) <= 1  # every ordered pair adjacent equally often


def test_williams_square_four_is_the_textbook_square():
    # Williams (1949) for 4 treatments, first row A B D C.
    assert williams_square(4) == [[0, 1, 3, 2], [1, 2, 0, 3], [2, 3, 1, 0], [3, 0, 2, 1]]


@pytest.mark.parametrize("bad", [0, -1, 2.0, True, "4"])
def test_williams_square_rejects_bad_n(bad):
    with pytest.raises(ValueError, match="n:"):
        williams_square(bad)


def test_schedule_balances_positions_and_carryover_over_four_participants():
    variants = ["SFM", "TSFM", "PSFM", "PTSFM"]
    scheds = [schedule_for(p, variants, 5) for p in range(4)]
    for sch in scheds:
        assert len(sch) == 20
        assert [t.index for t in sch] == list(range(1, 21))
        assert Counter(t.variant for t in sch) == {v: 5 for v in variants}
        for r in range(1, 6):
            assert sorted(t.variant for t in sch if t.round == r) == sorted(variants)
    for r in range(1, 6):
        firsts = [[t.variant for t in sch if t.round == r] for sch in scheds]
        for pos in range(4):
            assert sorted(f[pos] for f in firsts) == sorted(variants)
        adj = Counter((f[i], f[i + 1]) for f in firsts for i in range(3))
        assert len(adj) == 12 and set(adj.values()) == {1}


def test_schedule_rounds_differ_for_a_participant():
    sch = schedule_for(0, ["A", "B", "C", "D"], 4)
    rounds = [tuple(t.variant for t in sch if t.round == r) for r in range(1, 5)]
    assert len(set(rounds)) == 4


@pytest.mark.parametrize("kwargs, field", [
    (dict(participant_index=-1, variants=["A"], repeats=1), "participant_index"),
    (dict(participant_index=0, variants=[], repeats=1), "variants"),
    (dict(participant_index=0, variants=["A", "A"], repeats=1), "variants"),
    (dict(participant_index=0, variants=["A"], repeats=0), "repeats"),
])
def test_schedule_rejects_bad_input(kwargs, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        schedule_for(**kwargs)


def test_assign_codes_letters_are_a_permutation():
    seen = set()
    for _ in range(50):
        codes = assign_codes(["SFM", "TSFM", "PSFM", "PTSFM"])
        assert sorted(codes.values()) == ["A", "B", "C", "D"]
        seen.add(tuple(codes.values()))
    assert len(seen) > 1  # random, not the identity every time


def test_transition_table_happy_path_and_conflicts():
    s = "scheduled"
    for action in ("arm", "start", "finish", "rate", "invalid"):
        s = transition(s, action)
    assert s == "invalid"
    assert transition("running", "abort") == "aborted"
    assert transition("armed", "abort") == "aborted"
    assert transition("running", "interrupt") == "interrupted"
    with pytest.raises(ProtocolError, match="cannot start trial 7: it is scheduled"):
        transition("scheduled", "start", 7)
    with pytest.raises(ProtocolError, match="cannot rate"):
        transition("rated", "rate")
    with pytest.raises(ValueError, match="action"):
        transition("scheduled", "explode")


@given(st.sampled_from(STATES), st.sampled_from(sorted(TRANSITIONS)))
def test_transition_total(state, action):
    sources, target = TRANSITIONS[action]
    if state in sources:
        assert transition(state, action) == target
    else:
        with pytest.raises(ProtocolError):
            transition(state, action)


def test_counter_ignores_replaced_trials():
    states = [(i, False) for i in range(1, 4)] + [(4, True), (5, False), (6, False)]
    assert counter(states, 1) == (1, 5)
    assert counter(states, 5) == (4, 5)
    assert counter(states, 6) == (5, 5)
    assert counter(states, 4) == (4, 5)  # the aborted one shows the slot it had
