"""The send grid of the telemetry socket (app/control/pacing.py ``Metronome``), with
explicit times."""

from __future__ import annotations

import pytest

from app.control.pacing import Metronome


def test_the_metronome_keeps_its_grid_whatever_the_work_between_beats():
    m = Metronome(0.05)
    assert m.wait(10.0) == pytest.approx(0.05)  # the first beat: one period from now
    # 30 ms of work before each wait: still one beat per 50 ms (sleeping a whole period
    # after each message would give 1 / 80 ms).
    now = 10.05
    for _ in range(5):
        now += 0.03
        assert m.wait(now) == pytest.approx(0.02)
        now += 0.02
    assert now == pytest.approx(10.3)
    # A beat more than a period late (a stalled sender) restarts the grid: no burst.
    assert m.wait(now + 0.2) == 0.0
    assert m.wait(now + 0.2) == pytest.approx(0.05)
    with pytest.raises(ValueError, match="period"):
        Metronome(0.0)
