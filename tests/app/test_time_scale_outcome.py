"""The README's promise: a simulated trial's outcome does not depend on whether the machine
keeps up with ``--time-scale``. A trial run by the control loop's own thread on SimLink, at
a time scale this machine cannot keep up with and with a CPU hog on both cores
(``stress-ng --cpu 2``), against the same trial ticked by hand (no clock at all) and against
``nav_core.sim.run_trial`` for the same seed.
"""

from __future__ import annotations

import subprocess
import time

import pytest

from app.control.loop import ControlLoop, TrialPlan
from app.control.ticks import TrialInfo
from app.control.trial_run import COUNTDOWN_S
from app.lab.series_keeper import compute_metrics
from app.store.series import SeriesRecorder
from nav_core.params import Variant, params_for
from nav_core.sim import run_trial
from robot_link.sim_link import SimLink

SEED = 3
TIME_SCALE = 50.0  # 0.4 ms per tick: more than a 2-core machine keeps up with under the hog
KEYS = ("T_p", "D_min", "D_lat", "v_vic", "duration", "path_length")


def loop_trial(threaded: bool) -> tuple[dict, dict, dict]:
    """(metrics, end event, loop stats) of one SFM trial through the control loop."""
    link = SimLink("facing", seed=SEED, time_scale=TIME_SCALE, autostart=threaded)
    rec, events = SeriesRecorder(), []
    loop = ControlLoop(link, [rec], on_event=lambda kind, tid, data: events.append((kind, data)),
                       time_scale=TIME_SCALE)
    info = TrialInfo(trial_id=1, participant_code="P01", variant_code="X", variant="SFM", params={},
                     simulated=True)
    loop.arm(TrialPlan(1, info, Variant.SFM, params_for(Variant.SFM), timeout_s=60.0))
    loop.begin_countdown(1)
    try:
        t0 = time.monotonic()
        if threaded:
            loop.start()
            deadline = time.monotonic() + 300
            while not any(kind == "ended" for kind, _ in events) and time.monotonic() < deadline:
                time.sleep(0.05)
            loop.stop()
        else:
            while not any(kind == "ended" for kind, _ in events):
                loop.tick()
                link.step()
    finally:
        link.close()
    wall = time.monotonic() - t0
    ended = [d for kind, d in events if kind == "ended"]
    assert ended, "the trial did not end"
    return compute_metrics(rec.take(1)), ended[0], {**loop.stats.snapshot(), "wall_s": wall}


def test_a_threaded_trial_on_a_loaded_machine_has_the_metrics_of_run_trial():
    by_hand, _, _ = loop_trial(threaded=False)
    hog = subprocess.Popen(["stress-ng", "--cpu", "2", "--timeout", "300s", "--quiet"])
    try:
        time.sleep(0.5)
        threaded, ended, stats = loop_trial(threaded=True)
    finally:
        hog.kill()
        hog.wait(30)
    due = (ended["elapsed"] + COUNTDOWN_S) / TIME_SCALE
    print(f"\nthreaded trial at time scale {TIME_SCALE:g} under stress-ng --cpu 2: {stats['wall_s']:.2f} s "
          f"wall for {due:.2f} s due; {stats['overruns']} overruns")
    # The machine did not keep up (else this would not test the promise) ...
    assert stats["wall_s"] > 1.5 * due, (stats, due)
    # ... and the outcome is the same: exactly that of the trial ticked by hand,
    assert ended["state"] == "finished" and ended["reason"] == "goal", ended
    for key in KEYS:
        assert threaded[key] == pytest.approx(by_hand[key], abs=1e-12), key
    # and that of the batch simulator for the same seed, up to its own bookkeeping (run_trial
    # steps robot and pedestrians in one loop; the control loop commands, then the world
    # steps: sub-millimetre, sub-millisecond differences).
    reference = run_trial("facing", "SFM", seed=SEED).metrics.as_dict()
    for key in KEYS:
        assert threaded[key] == pytest.approx(reference[key], abs=2e-3), (key, threaded[key], reference[key])
