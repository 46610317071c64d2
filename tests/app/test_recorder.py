"""Per-trial rerun recordings, read back with rerun.chunk.RrdReader (no viewer)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from rerun.chunk import RrdReader

from app.control.ticks import TickRecord, TrialInfo
from app.recording.reader import read_columns, read_recording
from app.recording.writer import FORCE_KINDS, SCALARS, TrialRecorder
from nav_core import RobotState, navigate
from nav_core.dynamics import step_pose
from nav_core.params import Params, Variant, params_for
from nav_core.scenarios import hall
from robot_link.base import Health, Observation

HEALTH = Health(True, True, False, 0.0, 0.0)


def trial_ticks(trial_id: int, n: int = 240, variant=Variant.PTSFM, n_stopped: int = 10):
    """A passing run through nav_core.navigate: a 2nd pedestrian appears at tick 50,
    the walls move at tick 120, and the last ``n_stopped`` ticks have no navigator."""
    params = params_for(variant)
    walls = hall(-2.0, 16.0, 3.2)
    goal = np.array([12.0, 0.0])
    robot = RobotState(0.0, 0.05, 0.0, 0.0, 0.0)
    peds = np.array([[10.0, 0.2], [14.0, -1.0]])
    vel = np.array([[-1.2, 0.0], [-0.8, 0.1]])
    out = []
    dt = 0.02
    for k in range(n):
        if k == 120:
            walls = hall(-2.0, 16.0, 3.0)
        n_peds = 1 if k < 50 else 2
        p, v = peds[:n_peds].copy(), vel[:n_peds].copy()
        running = k < n - n_stopped
        nav = navigate(robot, p, v, walls, goal, params, variant, dt) if running else None
        obs = Observation(t=k * dt, robot=robot, ped_pos=p, ped_vel=v, ped_ids=np.arange(n_peds) + 1,
                          walls=walls, goal=goal, stamp_odom=k * dt, stamp_peds=k * dt,
                          stamp_walls=k * dt)
        v_cmd, w_cmd = (nav.v_cmd, nav.omega_cmd) if nav else (0.0, 0.0)
        out.append(TickRecord(t=k * dt, obs=obs, nav=nav, v_cmd=v_cmd, omega_cmd=w_cmd,
                              mode="trial" if running else "stopped", health=HEALTH,
                              compute_s=0.001, period_s=dt, trial_id=trial_id))
        x, y, th = step_pose(robot.x, robot.y, robot.theta, v_cmd, w_cmd, dt)
        robot = RobotState(x, y, th, v_cmd, w_cmd)
        peds = peds + vel * dt
    return out, params


def info(trial_id: int, params: Params, variant: str | None) -> TrialInfo:
    return TrialInfo(trial_id=trial_id, participant_code="P07", variant_code="C", variant=variant,
                     params=params.as_dict(), simulated=True)


def feed(rec: TrialRecorder, ticks, pause_every: int = 40) -> None:
    """Feed ticks in groups so the recorder writes several batches: after each group, wait
    until its thread has taken every tick, then for longer than ``batch_s``, so the next
    tick it takes is past its batch time whatever the machine's load (a fixed sleep is not:
    a loaded machine may not run the recorder's thread within it)."""
    for k, t in enumerate(ticks):
        rec.on_tick(t)
        if k % pause_every == pause_every - 1:
            deadline = time.monotonic() + 60.0
            while rec._pending > 0 and time.monotonic() < deadline:
                time.sleep(0.005)
            time.sleep(1.5 * rec.batch_s)


def record_one(tmp_path, trial_id=3, variant="PTSFM", state="finished", reason=None, **kw):
    ticks, params = trial_ticks(trial_id, **kw)
    rec = TrialRecorder(tmp_path, batch_s=0.05).start()
    rec.on_trial_start(info(trial_id, params, variant))
    feed(rec, ticks)
    rec.on_trial_end(info(trial_id, params, variant), state, reason)
    rec.stop()
    return rec, ticks, params


def rows(cols, entity):
    return len(cols[entity]["t"])


def test_recording_entities_rows_and_values(tmp_path):
    rec, ticks, params = record_one(tmp_path)
    path = tmp_path / "3.rrd"
    assert rec.written == {3: path} and path.stat().st_size > 0

    reader = RrdReader(str(path))
    stores = reader.recordings()
    assert len(stores) == 1 and stores[0].recording_id == "3"
    chunks = reader.stream().to_chunks()
    entities = {c.entity_path for c in chunks}
    for entity in ["/world/robot", "/world/peds", "/world/peds/velocity", "/world/peds/prediction",
                   "/world/walls", "/world/goal", "/world/path", "/trial/info", "/trial/outcome",
                   *[f"/world/forces/{k}" for k in FORCE_KINDS],
                   *[f"/scalars/{s}" for s in SCALARS]]:
        assert entity in entities, entity
    # Batched: the robot's rows arrive in several send_columns chunks that add up.
    robot_chunks = [c for c in chunks if c.entity_path == "/world/robot"]
    assert len(robot_chunks) > 1
    assert sum(c.num_rows for c in robot_chunks) == len(ticks)
    assert all("trial_time" in c.timeline_names for c in robot_chunks)

    cols = read_columns(path)
    n, n_nav = len(ticks), sum(t.nav is not None for t in ticks)
    for entity in ["/world/robot", "/world/peds", "/world/peds/velocity", "/world/peds/prediction",
                   *[f"/scalars/{s}" for s in SCALARS]]:
        assert rows(cols, entity) == n, entity
    for kind in FORCE_KINDS:
        assert rows(cols, f"/world/forces/{kind}") == n_nav, kind
    assert rows(cols, "/world/walls") == 2  # first tick + the one change
    np.testing.assert_allclose(cols["/world/walls"]["t"], [0.0, 120 * 0.02], atol=1e-9)

    np.testing.assert_allclose(cols["/world/robot"]["t"], [t.t for t in ticks], atol=1e-9)
    xyz = np.array([r[0] for r in cols["/world/robot"]["Transform3D:translation"]])
    np.testing.assert_allclose(xyz[:, :2], [[t.obs.robot.x, t.obs.robot.y] for t in ticks],
                               atol=1e-5)
    q = np.array([r[0] for r in cols["/world/robot"]["Transform3D:quaternion"]])
    theta = np.array([t.obs.robot.theta for t in ticks])
    np.testing.assert_allclose(q[:, 2:], np.column_stack([np.sin(theta / 2), np.cos(theta / 2)]),
                               atol=1e-6)

    # Pedestrians: 1 then 2 per row, positions as observed.
    peds = cols["/world/peds"]["Points3D:positions"]
    assert [len(r) for r in peds] == [len(t.obs.ped_pos) for t in ticks]
    np.testing.assert_allclose(np.array(peds[200])[:, :2], ticks[200].obs.ped_pos, atol=1e-5)
    assert cols["/world/peds"]["ped_id"][200] == [1, 2]
    # Prediction over T_h = 2 s (PTSFM): p → p + v T_h.
    strip = np.array(cols["/world/peds/prediction"]["LineStrips3D:strips"][60][1])
    p, v = ticks[60].obs.ped_pos[1], ticks[60].obs.ped_vel[1]
    np.testing.assert_allclose(strip[:, :2], [p, p + v * params.t_h], atol=1e-5)

    # Raw forces [N] against the navigator's output.
    social = cols["/world/forces/social"]
    k = 150
    np.testing.assert_allclose(np.column_stack([social["fx"][k], social["fy"][k]]),
                               ticks[k].nav.f_soc, rtol=1e-12)
    total = cols["/world/forces/total"]
    np.testing.assert_allclose([total["fx"][k][0], total["fy"][k][0]], ticks[k].nav.force,
                               rtol=1e-12)
    assert len(cols["/world/forces/boundary"]["fx"][k]) == 2

    # Scalars, computed here independently.
    scal = {s: np.array([r[0] for r in cols[f"/scalars/{s}"]["Scalars:scalars"]]) for s in SCALARS}
    np.testing.assert_allclose(scal["speed"], [t.obs.robot.v for t in ticks])
    np.testing.assert_allclose(scal["omega"], [t.obs.robot.omega for t in ticks])
    np.testing.assert_allclose(scal["v_cmd"], [t.v_cmd for t in ticks])
    np.testing.assert_allclose(scal["omega_cmd"], [t.omega_cmd for t in ticks])
    dist = [min(math.hypot(px - t.obs.robot.x, py - t.obs.robot.y) for px, py in t.obs.ped_pos)
            for t in ticks]
    np.testing.assert_allclose(scal["distance"], dist, rtol=1e-12)
    for t, value in zip(ticks, scal["pttc"]):
        if t.nav is None:
            assert math.isnan(value)
            continue
        finite = [c for c in t.nav.pttc if math.isfinite(c) and c > 0]
        assert (math.isnan(value) and not finite) or value == pytest.approx(min(finite))
    assert np.isfinite(scal["pttc"][:100]).all()  # approaching head-on: PTTC defined
    np.testing.assert_allclose(scal["force"][:n_nav],
                               [math.hypot(*t.nav.force) for t in ticks[:n_nav]])

    # Metadata.
    props = {k.rsplit("/", 1)[-1]: v for k, v in cols.items() if k.startswith("/__properties/")}
    trial = {name: vals[0][0] for name, vals in props["trial"].items() if name not in ("t", "_rows")}
    assert trial["participant_code"] == "P07" and trial["variant_code"] == "C"
    assert trial["variant"] == "PTSFM" and trial["trial_id"] == 3
    assert props["params"]["alpha"][0][0] == pytest.approx(params.alpha)
    assert props["params"]["t_h"][0][0] == pytest.approx(2.0)
    assert props["outcome"]["state"][0][0] == "finished"
    assert props["outcome"]["ticks"][0][0] == n


def test_blinded_trial_does_not_record_the_variant(tmp_path):
    record_one(tmp_path, trial_id=4, variant=None)
    cols = read_columns(tmp_path / "4.rrd")
    strings = [str(x) for e in cols.values() for k, v in e.items() if k not in ("t", "_rows")
               for x in _flatten(v) if isinstance(x, str)]
    assert any("P07" in s for s in strings)  # metadata is there ...
    assert not any(name in s for s in strings for name in ("PTSFM", "PSFM", "TSFM", "SFM"))
    assert "variant" not in cols["/__properties/trial"]
    # The parameters would tell it too (T_h = 0 only for SFM/TSFM): withheld as well, and
    # the predictions are drawn over the default 2 s rather than the variant's T_h.
    assert "/__properties/params" not in cols
    assert read_recording(tmp_path / "4.rrd").variant is None


def test_variant_disclosed_at_the_end_is_recorded_then(tmp_path):
    ticks, params = trial_ticks(14, n=40, n_stopped=0)
    rec = TrialRecorder(tmp_path, batch_s=0.05).start()
    rec.on_trial_start(info(14, params, None))
    feed(rec, ticks)
    rec.on_trial_end(info(14, params, "PTSFM"), "finished", None)
    rec.stop()
    series = read_recording(tmp_path / "14.rrd")
    assert series.variant == Variant.PTSFM and series.params == params


def _flatten(v):
    if isinstance(v, list):
        for x in v:
            yield from _flatten(x)
    else:
        yield v


def test_aborted_trial_is_finalized(tmp_path):
    record_one(tmp_path, trial_id=5, state="aborted", reason="E-STOP pressed", n=120)
    cols = read_columns(tmp_path / "5.rrd")  # readable: the file was closed with its footer
    outcome = cols["/__properties/outcome"]
    assert outcome["state"][0][0] == "aborted" and outcome["reason"][0][0] == "E-STOP pressed"
    assert rows(cols, "/world/robot") == 120
    assert "aborted" in cols["/trial/outcome"]["TextDocument:text"][0][0]


def test_stop_mid_trial_finalizes_the_recording(tmp_path):
    ticks, params = trial_ticks(6, n=80, n_stopped=0)
    rec = TrialRecorder(tmp_path, batch_s=0.05).start()
    rec.on_trial_start(info(6, params, "PTSFM"))
    feed(rec, ticks)
    rec.stop()  # server shutdown without on_trial_end
    cols = read_columns(tmp_path / "6.rrd")
    assert rows(cols, "/world/robot") == 80
    outcome = cols["/__properties/outcome"]
    assert outcome["state"][0][0] == "aborted" and "stopped" in outcome["reason"][0][0]
    assert rec.written == {6: tmp_path / "6.rrd"}


def test_ticks_outside_the_trial_are_ignored_and_trials_stay_separate(tmp_path):
    ticks_a, params = trial_ticks(8, n=60, n_stopped=0)
    ticks_b, _ = trial_ticks(9, n=40, n_stopped=0)
    rec = TrialRecorder(tmp_path, batch_s=0.05).start()
    for t in ticks_a[:10]:
        rec.on_tick(t)  # before the trial started: not recorded
    rec.on_trial_start(info(8, params, "PTSFM"))
    feed(rec, ticks_a)
    feed(rec, ticks_b[:5])  # another trial's ticks: not recorded in trial 8
    rec.on_trial_end(info(8, params, "PTSFM"), "finished", None)
    rec.on_trial_start(info(9, params, "PTSFM"))
    feed(rec, ticks_b)
    rec.on_trial_end(info(9, params, "PTSFM"), "finished", None)
    rec.stop()
    for tid, n in ((8, 60), (9, 40)):
        reader = RrdReader(str(tmp_path / f"{tid}.rrd"))
        assert [s.recording_id for s in reader.recordings()] == [str(tid)]
        assert rows(read_columns(tmp_path / f"{tid}.rrd"), "/world/robot") == n


def test_full_queue_drops_ticks_instead_of_blocking(tmp_path):
    ticks, params = trial_ticks(10, n=30, n_stopped=0)
    rec = TrialRecorder(tmp_path, batch_s=0.05, max_pending=0).start()
    rec.on_trial_start(info(10, params, "PTSFM"))
    feed(rec, ticks)
    rec.on_trial_end(info(10, params, "PTSFM"), "finished", None)
    rec.stop()
    assert rec.dropped == 30
    cols = read_columns(tmp_path / "10.rrd")
    assert "/world/robot" not in cols
    assert cols["/__properties/outcome"]["dropped_ticks"][0][0] == 30


def test_read_recording_gives_back_the_frames(tmp_path):
    _, ticks, params = record_one(tmp_path, trial_id=11)
    series = read_recording(tmp_path / "11.rrd")
    assert series.trial_id == 11 and series.variant == Variant.PTSFM
    assert series.params == params
    assert len(series.frames) == len(ticks)
    f, t = series.frames[130], ticks[130]
    assert f.t == pytest.approx(t.t)
    assert (f.x, f.y) == pytest.approx((t.obs.robot.x, t.obs.robot.y), abs=1e-5)
    assert f.theta == pytest.approx(t.obs.robot.theta, abs=1e-6)
    np.testing.assert_allclose(f.ped_pos, t.obs.ped_pos, atol=1e-5)
    np.testing.assert_allclose(f.ped_vel, t.obs.ped_vel, atol=1e-5)
    np.testing.assert_allclose(f.force, t.nav.force)
    np.testing.assert_allclose(f.f_bnd, t.nav.f_bnd)
    np.testing.assert_allclose(f.walls, t.obs.walls, atol=1e-6)  # the changed walls
    assert series.frames[-1].force is None  # stopped ticks: no navigator output
    assert series.at(130 * 0.02 + 0.001).t == pytest.approx(t.t)


def test_bad_arguments():
    with pytest.raises(ValueError, match="batch_s"):
        TrialRecorder("/tmp/x", batch_s=0)


# ---- pedsafe replay --------------------------------------------------------------------
def test_replay_command_finds_the_recording_and_the_viewer(tmp_path, capsys):
    import sys
    from pathlib import Path

    from app.cli import main

    record_one(tmp_path / "recordings", trial_id=15, n=20)
    assert main(["replay", "15", "--data", str(tmp_path), "--print"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == str(tmp_path / "recordings" / "15.rrd")
    viewer = Path(sys.executable).parent / "rerun"
    assert viewer.is_file()  # the viewer rerun-sdk ships
    assert out[1] == f"{viewer} {tmp_path / 'recordings' / '15.rrd'}"
    # A path works too.
    assert main(["replay", str(tmp_path / "recordings" / "15.rrd"), "--print"]) == 0


@pytest.mark.parametrize("trial, needle", [("16", "no recording of trial 16"),
                                           ("abc", "TRIAL: expected a trial id"),
                                           ("-3", "TRIAL: trial ids are >= 0"),
                                           ("missing.rrd", "TRIAL: no recording at")])
def test_replay_command_bad_trial_is_one_line_and_exit_2(tmp_path, capsys, trial, needle):
    from app.cli import main

    assert main(["replay", trial, "--data", str(tmp_path), "--print"]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1
