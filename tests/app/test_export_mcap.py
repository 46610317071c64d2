"""A stored trial exported as MCAP (GET /api/trials/{id}/trial.mcap, `pedsafe export --mcap`)
and read back with the mcap library: every tick's messages, decodable, in the ROS 2 profile."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from app.cli import main
from app.store.repository import Store
from app.store.series import load_series
from robot_link.ros import msgs


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    data = tmp_path_factory.mktemp("study")
    assert main(["demo", "--data", str(data), "--participants", "1", "--repeats", "1", "--workers", "1"]) == 0
    store = Store.open(data)
    trial = next(t for t in store.trials() if t.series_path)
    series = load_series(data / trial.series_path)
    store.close()
    return data, trial, series


def _read(path):
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        header = reader.get_header()
        summary = reader.get_summary()
        out = {}
        for schema, channel, message in reader.iter_messages():
            out.setdefault(channel.topic, []).append((schema.name, message.log_time, bytes(message.data)))
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    return header, summary, out, meta


def test_the_exported_mcap_has_every_message_the_trial_had(study, tmp_path, capsys):
    data, trial, series = study
    out = tmp_path / "t.mcap"
    assert main(["export", str(trial.id), "--mcap", "--data", str(data), "--out", str(out)]) == 0
    header, summary, topics, meta = _read(out)
    assert header.profile == "ros2"
    assert all(s.encoding == "ros2msg" for s in summary.schemas.values())
    assert all(c.message_encoding == "cdr" for c in summary.channels.values())
    n = series["t"].size
    for topic in ("/odom", "/tf", "/cmd_vel", "/pedsafe/pedestrians", "/pedsafe/forces"):
        assert len(topics[topic]) == n, topic
    assert len(topics["/pedsafe/walls"]) == 1 and len(topics["/pedsafe/trial"]) == 1
    # The odometry and the commands, tick by tick, as the series has them.
    odom = [msgs.decode_odometry(d) for _, _, d in topics["/odom"]]
    assert np.allclose([[o.x, o.y] for o in odom], series["robot_xy"], atol=1e-12)
    assert np.allclose([o.v for o in odom], series["robot_v"], atol=1e-12)
    cmd = np.array([msgs.decode_twist(d) for _, _, d in topics["/cmd_vel"]])
    assert np.allclose(cmd, np.c_[series["v_cmd"], series["omega_cmd"]], atol=1e-12)
    t0 = float(trial.started_at)
    stamps = np.array([ns for _, ns, _ in topics["/odom"]]) * 1e-9 - t0
    assert np.allclose(stamps, series["t"], atol=1e-6)
    # The pedestrians the metrics used: one sphere per seen pedestrian per tick.
    arrays = [msgs.decode(d, "visualization_msgs/msg/MarkerArray") for _, _, d in topics["/pedsafe/pedestrians"]]
    seen = np.isfinite(series["ped_xy"]).all(axis=-1).sum(axis=1)
    assert [sum(m.ns == "pedestrians" for m in a.markers) for a in arrays] == seen.tolist()
    first = next(i for i in range(n) if seen[i])
    sphere = next(m for m in arrays[first].markers if m.ns == "pedestrians")
    assert [sphere.pose.position.x, sphere.pose.position.y] == pytest.approx(series["ped_xy"][first, 0].tolist())
    info = json.loads(msgs.decode(topics["/pedsafe/trial"][0][2], "std_msgs/msg/String").data)
    assert info["trial_id"] == trial.id
    assert json.loads(meta["pedsafe"]["metrics"])["D_min"] == pytest.approx(trial.metrics["D_min"])
    assert "wrote" in capsys.readouterr().out


def test_export_refuses_a_data_dir_without_a_study(tmp_path, capsys):
    assert main(["export", "1", "--mcap", "--data", str(tmp_path)]) == 2
    assert "no study database" in capsys.readouterr().err
    assert not (tmp_path / "pedsafe.db").exists()


def test_export_names_an_unknown_trial(study, tmp_path, capsys):
    data, _, _ = study
    assert main(["export", "999999", "--mcap", "--data", str(data), "--out", str(tmp_path / "x.mcap")]) == 2
    assert "999999" in capsys.readouterr().err


def test_the_console_serves_the_same_file(study, tmp_path):
    from fastapi.testclient import TestClient

    from app.web.server import ServerConfig, create_app

    data, trial, series = study
    app = create_app(ServerConfig(data_dir=data, password="pw-for-tests", view=False, rerun=False))
    with TestClient(app, base_url="http://127.0.0.1") as client:  # a Host the server answers
        token = client.post("/api/login", json={"password": "pw-for-tests"}).json()["token"]
        r = client.get(f"/api/trials/{trial.id}/trial.mcap", headers={"Authorization": f"Bearer {token}"})
        assert r.status_code == 200 and r.headers["content-type"] == "application/x-mcap"
        assert client.get(f"/api/trials/{trial.id}/trial.mcap").status_code == 401
    f = tmp_path / "api.mcap"
    f.write_bytes(r.content)
    _, _, topics, _ = _read(f)
    assert len(topics["/odom"]) == series["t"].size
