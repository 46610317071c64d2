"""Scoring recorded rosbag2 bags: an emulated trial written with rosbags' own writer (both
storage formats), scored through the robot's perception, against what the trial measured
while it ran; topic names from the config alone; broken, foreign and truncated bags."""

from __future__ import annotations

import csv
import math
import os
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.web.routes.results import CSV_COLUMNS
from nav_core.metrics import trial_metrics
from robot_link.bags.reader import BagError
from robot_link.bags.record import record_trial
from robot_link.bags.score import score_bag
from robot_link.config import config_from_dict, load_config
from robot_link.ros import msgs

MARKERS = "/pedsafe/markers"


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One TSFM trial of the facing scenario, recorded once into a sqlite3 and an mcap bag."""
    d = tmp_path_factory.mktemp("bags")
    live = record_trial([(d / "trial_db3", "sqlite3"), (d / "trial_mcap", "mcap")], variant="TSFM",
                        seed=1, markers=MARKERS)
    return d, live


def _live_metrics(live):
    """The metrics the trial had live: odometry and the tracks perception gave at each tick."""
    return trial_metrics(live.t, live.robot[:, :2], live.robot[:, 2], live.robot[:, 3], live.tracks,
                         live.track_vel, start=live.robot[0, :2], goal=live.goal).as_dict()


@pytest.mark.parametrize("bag", ["trial_db3", "trial_mcap"])
def test_a_recorded_trial_scores_as_it_measured_live_in_both_storage_formats(recorded, bag):
    d, live = recorded
    assert live.end_reason == "goal"
    score = score_bag(d / bag, load_config())
    assert score.truncated == "" and len(score.trials) == 1
    trial = score.trials[0]
    m, want = trial.metrics, _live_metrics(live)
    # Same samples and the same perception: only the axis differs (the bag's goal is the
    # robot's end pose, 0.5 m short of the trial's at 30 m) and log times are whole ns.
    assert trial.samples == live.t.size
    assert m["duration"] == pytest.approx(want["duration"], abs=1e-6)
    assert m["path_length"] == pytest.approx(want["path_length"], rel=1e-9)
    assert m["rho_max"] == pytest.approx(want["rho_max"], rel=1e-9)
    for k in ("T_p", "D_min", "v_vic", "time_in_personal_zone"):
        assert m[k] == pytest.approx(want[k], rel=1e-5), k
    assert m["D_lat"] == pytest.approx(want["D_lat"], abs=0.01)
    assert m["passed"] is True and want["passed"] is True
    # And physically right: D_min within 15 cm of the true pedestrian's.
    true = trial_metrics(live.t, live.robot[:, :2], live.robot[:, 2], live.robot[:, 3], live.truth_ped,
                         np.zeros_like(live.truth_ped), start=live.start, goal=live.goal).as_dict()
    assert abs(m["D_min"] - true["D_min"]) < 0.15
    # Every topic the robot has was in the bag and is reported.
    cfg = load_config()
    names = {cfg.topics.odom, cfg.topics.cmd_vel, cfg.topics.scout_status, cfg.topics.lidar,
             *(cfg.camera_topic(c) for c in cfg.cameras)}
    assert names <= set(trial.topics)
    assert trial.topics[cfg.topics.odom].messages == live.t.size
    assert trial.topics[cfg.topics.odom].max_gap == pytest.approx(0.02, abs=1e-6)
    assert all(r.malformed == 0 for r in trial.topics.values())
    assert 0.2 < trial.coverage <= 1.0


def test_markers_and_cmd_vel_activity_find_the_same_trial(recorded):
    d, live = recorded
    by_cmd = score_bag(d / "trial_mcap", load_config()).trials
    by_markers = score_bag(d / "trial_mcap", load_config(), markers=MARKERS).trials
    assert [t.window.how for t in by_markers] == ["markers"]
    assert by_markers[0].window.start == pytest.approx(live.t0, abs=1e-6)
    assert by_markers[0].window.start == pytest.approx(by_cmd[0].window.start, abs=1e-6)
    assert by_markers[0].metrics["D_min"] == pytest.approx(by_cmd[0].metrics["D_min"], rel=1e-9)


def test_an_explicit_window_scores_only_that_span(recorded):
    d, live = recorded
    trial = score_bag(d / "trial_db3", load_config(), explicit=[(live.t0, live.t0 + 5.0)]).trials[0]
    assert trial.window.how == "window" and trial.samples == 251


def _renamed(src: Path, dst: Path, rename: dict[str, str]) -> None:
    """Copy a bag with its topics renamed, with rosbags' reader and writer."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer

    with Reader(src) as r, Writer(dst, version=8, storage_plugin=StoragePlugin.SQLITE3) as w:
        conns = {c.id: w.add_connection(rename.get(c.topic, c.topic), c.msgtype, typestore=msgs.typestore())
                 for c in r.connections}
        for c, stamp, data in r.messages():
            w.write(conns[c.id], stamp, data)


def test_a_bag_with_other_topic_names_scores_through_the_config_alone(recorded, tmp_path):
    d, live = recorded
    cfg = load_config()
    rename = {cfg.topics.odom: "/scout/odom", cfg.topics.cmd_vel: "/scout/cmd_vel",
              cfg.topics.lidar: "/mid360/points",
              **{cfg.camera_topic(c): f"/{c.name}/body" for c in cfg.cameras}}
    _renamed(d / "trial_db3", tmp_path / "renamed", rename)
    with pytest.raises(BagError, match=r"missing topic /odom"):
        score_bag(tmp_path / "renamed", cfg)
    toml = tmp_path / "robot.toml"
    toml.write_text('[topics]\nodom = "/scout/odom"\ncmd_vel = "/scout/cmd_vel"\nlidar = "/mid360/points"\n'
                    'camera_suffix = "/body"\n')
    other = config_from_dict(tomllib.loads(toml.read_text()))
    m = score_bag(tmp_path / "renamed", other).trials[0].metrics
    want = score_bag(d / "trial_db3", cfg).trials[0].metrics
    assert m == pytest.approx(want, rel=1e-12, nan_ok=True)
    # The CLI takes the same file: the console's CSV columns, one trial.
    out = tmp_path / "trials.csv"
    assert main(["score", str(tmp_path / "renamed"), "--config", str(toml), "--out", str(out),
                 "--variant", "tsfm"]) == 0
    rows = list(csv.DictReader(out.open()))
    assert tuple(rows[0].keys()) == CSV_COLUMNS and len(rows) == 1
    assert rows[0]["variant"] == "TSFM" and rows[0]["state"] == "finished"
    assert float(rows[0]["D_min"]) == pytest.approx(want["D_min"], rel=1e-9)


def test_a_file_that_is_not_a_bag_is_one_clear_line(tmp_path, capsys):
    junk = tmp_path / "notes.db3"
    junk.write_bytes(b"these are field notes, not a bag\n" * 10)
    with pytest.raises(BagError, match=r"notes.db3: not a (readable )?rosbag2 recording"):
        score_bag(junk, load_config())
    assert main(["score", str(junk)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "notes.db3" in err[0]
    assert main(["score", str(tmp_path / "nowhere")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_a_topic_of_an_unexpected_type_is_named(tmp_path):
    from rosbags.rosbag2 import Writer

    with Writer(tmp_path / "foreign", version=8) as w:
        c = w.add_connection("/odom", "std_msgs/msg/String", typestore=msgs.typestore())
        w.add_connection("/cmd_vel", msgs.TWIST, typestore=msgs.typestore())
        w.write(c, 1, msgs.encode_any("std_msgs/msg/String", data="hello"))
    with pytest.raises(BagError, match=r"topic /odom has type std_msgs/msg/String, expected nav_msgs/msg/Odometry"):
        score_bag(tmp_path / "foreign", load_config())


def test_malformed_messages_are_counted_and_the_rest_scored(recorded, tmp_path):
    from rosbags.rosbag2 import Reader, Writer

    d, _ = recorded
    cam = load_config().camera_topic(load_config().cameras[0])
    with Reader(d / "trial_db3") as r, Writer(tmp_path / "bad", version=8) as w:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=msgs.typestore()) for c in r.connections}
        bad = 0
        for c, stamp, data in r.messages():
            if c.topic == cam and bad < 7:
                data, bad = b"\x00\x01\x00\x00garbage", bad + 1
            w.write(conns[c.id], stamp, data)
    trial = score_bag(tmp_path / "bad", load_config()).trials[0]
    assert trial.metrics is not None
    assert trial.topics[cam].malformed == 7


def test_a_truncated_mcap_is_scored_up_to_where_it_breaks(recorded, tmp_path, capsys):
    d, live = recorded
    bag = tmp_path / "cut"
    shutil.copytree(d / "trial_mcap", bag)
    f = next(bag.glob("*.mcap"))
    os.truncate(f, f.stat().st_size // 2)
    score = score_bag(bag, load_config())
    assert score.truncated.startswith("bag breaks after ")
    broke_at = float(score.truncated.split()[3])
    assert 2.0 < broke_at < live.t0 + live.t[-1]
    assert score.trials and score.trials[0].window.end <= broke_at + 1e-6
    assert main(["score", str(bag), "--out", str(tmp_path / "t.csv")]) == 0
    assert "bag breaks after" in capsys.readouterr().err


def test_a_recording_killed_before_it_closed_is_read_from_its_database(recorded, tmp_path):
    d, _ = recorded
    bag = tmp_path / "killed"
    shutil.copytree(d / "trial_db3", bag)
    (bag / "metadata.yaml").unlink()  # rosbag2 writes it when the recording closes
    score = score_bag(bag, load_config())
    assert score.truncated.startswith("bag damaged")
    want = score_bag(d / "trial_db3", load_config()).trials[0].metrics
    assert score.trials[0].metrics == pytest.approx(want, rel=1e-12, nan_ok=True)


def test_a_database_cut_in_half_is_refused_with_the_reason(recorded, tmp_path):
    d, _ = recorded
    bag = tmp_path / "half"
    shutil.copytree(d / "trial_db3", bag)
    f = next(bag.glob("*.db3"))
    os.truncate(f, f.stat().st_size // 2)
    with pytest.raises(BagError, match=r"half: not a (readable )?rosbag2 recording \(.*malformed"):
        score_bag(bag, load_config())


def test_bad_windows_and_goals_are_usage_errors(recorded, capsys):
    d, _ = recorded
    for args in (["--window", "5:2"], ["--window", "x"], ["--goal", "1"], ["--goal", "nan,0"]):
        assert main(["score", str(d / "trial_db3"), *args]) == 2
        assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not math.isnan(0.0)


# ---------------------------------------------------------------- pedsafe import-bag


def _study(tmp_path):
    from app.store.repository import Store

    store = Store.open(tmp_path)
    store.add_participant({"code": "P-07", "age": 30, "gender": "female", "experience": "none", "trust": 3,
                           "consent": True})
    return store


def test_import_bag_fills_a_scheduled_trial_as_an_imported_real_trial(recorded, tmp_path, capsys):
    from app.lab.series_keeper import compute_metrics
    from app.store.series import load_series

    d, _ = recorded
    store = _study(tmp_path)
    before = {t.id: t.state for t in store.trials()}
    ratings = tmp_path / "ratings.csv"
    ratings.write_text("comfort,smoothness,distance,speed\n4,5,3,4\n")
    assert main(["import-bag", str(d / "trial_mcap"), "--data", str(tmp_path), "--participant", "p-07",
                 "--variant", "TSFM", "--ratings", str(ratings)]) == 0
    assert "imported trial" in capsys.readouterr().out
    changed = [t for t in store.trials() if t.state != before[t.id]]
    assert len(changed) == 1
    t = changed[0]
    want = score_bag(d / "trial_mcap", load_config()).trials[0].metrics
    assert t.variant == "TSFM" and t.state == "rated" and t.end_reason == "imported"
    assert not t.simulated
    assert t.ratings == {"comfort": 4, "smoothness": 5, "distance": 3, "speed": 4}
    assert t.metrics == pytest.approx(want, rel=1e-12, nan_ok=True)
    # The series file is the console's format: the console's own metrics agree.
    series = load_series(tmp_path / t.series_path)
    assert compute_metrics(series) == pytest.approx(want, rel=1e-9, nan_ok=True)
    ev = [e for e in store.events(t.id) if e["kind"] == "import"]
    from robot_link.bags.reader import file_hash
    assert ev and ev[0]["detail"]["bag"] == "trial_mcap" and ev[0]["detail"]["sha256"] == file_hash(d / "trial_mcap")
    store.close()


def test_import_bag_refuses_bad_input_and_writes_nothing(recorded, tmp_path, capsys):
    d, _ = recorded
    store = _study(tmp_path)
    before = store.trials()
    bad = tmp_path / "bad.csv"
    bad.write_text("comfort,smoothness,distance,speed\n4,9,3,4\n")
    cases = [(["--participant", "NOBODY"], "no participant 'NOBODY'"),
             (["--participant", "P-07", "--ratings", str(bad)], "row 2 column smoothness"),
             (["--participant", "P-07", "--ratings", str(tmp_path / "none.csv")], "not a readable file")]
    for extra, message in cases:
        assert main(["import-bag", str(d / "trial_db3"), "--data", str(tmp_path), *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
    assert store.trials() == before
    assert main(["import-bag", str(d / "trial_db3"), "--data", str(tmp_path / "empty"), "--participant", "P-07"]) == 2
    assert not (tmp_path / "empty" / "pedsafe.db").exists()
    store.close()


def test_a_recorded_tracks_topic_replaces_perception(recorded, tmp_path):
    """Tracks already in the odom frame (the ZED wrapper's world-frame objects): the true
    pedestrian written as such scores the true pedestrian's metrics."""
    from rosbags.rosbag2 import Reader, Writer

    from robot_link.ros import msgs_sensors

    d, live = recorded
    cfg = load_config()
    dt = 0.02
    truth_vel = np.gradient(live.truth_ped, dt, axis=0)
    keep = {cfg.topics.odom, cfg.topics.cmd_vel}
    with Reader(d / "trial_db3") as r, Writer(tmp_path / "tracks", version=8) as w:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=msgs.typestore())
                 for c in r.connections if c.topic in keep}
        tracks = w.add_connection("/people", msgs.OBJECTS_STAMPED, typestore=msgs.typestore())
        start_ns = None
        for c, stamp, data in r.messages():
            start_ns = stamp if start_ns is None else start_ns
            if c.id in conns:
                w.write(conns[c.id], stamp, data)
            if c.topic == cfg.topics.odom:
                k = int(round((stamp - start_ns) * 1e-9 / dt - live.t0 / dt))
                if 0 <= k < live.t.size:
                    pos = np.c_[live.truth_ped[k], np.zeros(len(live.truth_ped[k]))]
                    vel = np.c_[truth_vel[k], np.zeros(len(truth_vel[k]))]
                    objs = msgs_sensors.make_camera_objects(0.0, "odom", pos, velocity=vel)
                    w.write(tracks, stamp, msgs_sensors.encode_objects(objs))
    m = score_bag(tmp_path / "tracks", cfg, tracks="/people").trials[0].metrics
    true = trial_metrics(live.t, live.robot[:, :2], live.robot[:, 2], live.robot[:, 3], live.truth_ped,
                         truth_vel, start=live.robot[0, :2], goal=live.robot[-1, :2]).as_dict()
    for k in ("D_min", "T_p", "D_lat", "time_in_personal_zone"):
        assert m[k] == pytest.approx(true[k], rel=1e-6), k
