"""robot.toml loading and the key expressions of both formats."""

from __future__ import annotations

import math

import pytest

from robot_link.config import DEFAULT_CONFIG, LinkConfig, RosSettings, config_from_dict, key_expr, load_config, ros_name
from robot_link.ros import msgs


def test_packaged_config_matches_the_design_defaults():
    cfg = load_config()
    assert cfg == load_config(DEFAULT_CONFIG)
    assert cfg.zenoh.mode == "client" and cfg.zenoh.connect == ("tcp/127.0.0.1:7447",)
    assert cfg.zenoh.multicast_scouting is False and cfg.zenoh.listen == ()
    assert (cfg.topics.cmd_vel, cfg.topics.odom, cfg.topics.scout_status, cfg.topics.lidar) == \
        ("/cmd_vel", "/odom", "/scout_status", "/livox/lidar")
    assert [cfg.camera_topic(c) for c in cfg.cameras] == [
        "/zed_left/zed_node/body_trk/skeletons", "/zed_right/zed_node/body_trk/skeletons"]
    assert [math.degrees(c.yaw) for c in cfg.cameras] == pytest.approx([33.0, -33.0])
    assert all(math.degrees(c.fov) == pytest.approx(114.0) for c in cfg.cameras)
    assert (cfg.safety.odom_timeout, cfg.safety.perception_timeout, cfg.safety.heartbeat_hz) == (0.2, 0.3, 50.0)
    assert (cfg.limits.v_max, cfg.limits.omega_max) == (3.0, 2.52)
    assert cfg.perception.process is True  # perception off the control loop's GIL
    assert cfg.trial.goal == "odom"  # fixed in odom unless asked (app/lab/trial_world.py)
    assert cfg == LinkConfig()  # the file states the code defaults


def test_toml_overrides(tmp_path):
    p = tmp_path / "robot.toml"
    p.write_text('[zenoh]\nmode = "peer"\nlisten = ["tcp/127.0.0.1:7001"]\nconnect = []\n'
                 '[ros]\nkey_format = "rmw_zenoh"\ndomain_id = 3\n'
                 '[[cameras]]\nname = "front"\nyaw_deg = 10\nfov_deg = 90\n'
                 '[limits]\nv_max = 1.2\n[safety]\nodom_timeout = 0.1\n'
                 '[perception]\nprocess = false\n[trial]\ngoal = "arm"\n')
    cfg = load_config(p)
    assert cfg.zenoh.mode == "peer" and cfg.zenoh.listen == ("tcp/127.0.0.1:7001",)
    assert cfg.ros.key_format == "rmw_zenoh" and cfg.ros.domain_id == 3
    assert [c.name for c in cfg.cameras] == ["front"] and cfg.cameras[0].yaw == pytest.approx(math.radians(10))
    assert cfg.limits.v_max == 1.2 and cfg.limits.omega_max == 2.52 and cfg.safety.odom_timeout == 0.1
    assert cfg.perception.process is False and cfg.trial.goal == "arm"


@pytest.mark.parametrize("data, field", [
    ({"zenoh": {"mode": "server"}}, "zenoh.mode"),
    ({"zenoh": {"conect": []}}, "zenoh.conect"),
    ({"zenoh": {"connect": ["localhost"]}}, "zenoh.connect"),
    ({"zenoh": {"connect": []}}, "zenoh.connect"),
    ({"ros": {"key_format": "dds"}}, "ros.key_format"),
    ({"ros": {"namespace": "bad ns"}}, "ros.namespace"),
    ({"ros": {"domain_id": 300}}, "ros.domain_id"),
    ({"ros": {"domain_id": True}}, "ros.domain_id"),
    ({"topics": {"odom": "/odom//x"}}, "topics.odom"),
    ({"topics": {"cmd_vel": "cmd vel"}}, "topics.cmd_vel"),
    ({"limits": {"v_max": "fast"}}, "limits.v_max"),
    ({"safety": {"odom_timeout": -1}}, "safety.odom_timeout"),
    ({"cameras": [{"name": "a"}, {"name": "a"}]}, "cameras.name"),
    ({"cameras": [{"name": "a", "fov_deg": 400}]}, "fov"),
    ({"robot": {}}, "robot"),
    ({"perception": {"process": "yes"}}, "perception.process"),
    ({"perception": {"procces": True}}, "perception.procces"),
    ({"perception": {"nice": 20}}, "perception.nice"),
    ({"perception": {"nice": 2.5}}, "perception.nice"),
    ({"perception": {"priority": 99}}, "perception.priority"),
    ({"perception": {"priority": -1}}, "perception.priority"),
    ({"realtime": {"priority": 100}}, "realtime.priority"),
    ({"realtime": {"priority": True}}, "realtime.priority"),
    ({"realtime": {"prio": 10}}, "realtime.prio"),
    ({"trial": {"goal": "world"}}, "trial.goal"),
    ({"trial": {"goal": 1}}, "trial.goal"),
    ({"trial": {"gaol": "arm"}}, "trial.gaol"),
])
def test_bad_config_names_the_key(data, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        config_from_dict(data)


def test_unreadable_or_invalid_file(tmp_path):
    with pytest.raises(ValueError, match="cannot read"):
        load_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[zenoh\n")
    with pytest.raises(ValueError, match="bad.toml"):
        load_config(bad)


def test_bridge_keys():
    ros = RosSettings()
    assert key_expr("/cmd_vel", msgs.TWIST, ros) == "cmd_vel"
    assert key_expr("/zed_left/zed_node/body_trk/skeletons", msgs.OBJECTS_STAMPED, ros) == \
        "zed_left/zed_node/body_trk/skeletons"
    assert key_expr("/cmd_vel", msgs.TWIST, RosSettings(namespace="/robot1/")) == "robot1/cmd_vel"
    assert ros_name("/livox/lidar", "a/b") == "a/b/livox/lidar"


def test_rmw_zenoh_keys():
    humble = RosSettings(key_format="rmw_zenoh", domain_id=0)
    assert key_expr("/cmd_vel", msgs.TWIST, humble) == \
        "0/cmd_vel/geometry_msgs::msg::dds_::Twist_/TypeHashNotSupported"
    assert key_expr("/odom", msgs.ODOMETRY, humble, subscribe=True) == "0/odom/nav_msgs::msg::dds_::Odometry_/*"
    jazzy = RosSettings(key_format="rmw_zenoh", domain_id=5, rmw_distro="jazzy", namespace="r1")
    assert key_expr("/cmd_vel", msgs.TWIST, jazzy) == ("5/r1/cmd_vel/geometry_msgs::msg::dds_::Twist_/"
                                                      "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a")


def test_key_expr_rejects_bad_topics():
    for bad in ("", "/", "/a/*", "a//b", "/1abc"):
        with pytest.raises(ValueError, match="topic"):
            key_expr(bad, msgs.TWIST, RosSettings())


def test_link_config_layers_robot_toml_then_zenoh_file_then_flags(tmp_path):
    from robot_link.config import link_config

    toml = tmp_path / "robot.toml"
    toml.write_text('[zenoh]\nconnect = ["tcp/10.0.0.1:7447"]\n[topics]\nodom = "/wheel/odom"\n')
    zfile = tmp_path / "zenoh.json5"
    zfile.write_text('{ mode: "peer" }')
    cfg = link_config(toml)
    assert cfg.zenoh.connect == ("tcp/10.0.0.1:7447",) and cfg.topics.odom == "/wheel/odom"
    cfg = link_config(toml, zfile)
    assert cfg.zenoh.config_file == str(zfile) and cfg.zenoh.connect is None  # the file rules
    cfg = link_config(toml, zfile, mode="client", connect=["tcp/10.0.0.2:7447"], listen=None)
    assert cfg.zenoh.mode == "client" and cfg.zenoh.connect == ("tcp/10.0.0.2:7447",)
    assert cfg.zenoh.listen is None and cfg.zenoh.config_file == str(zfile)  # not given: the file's
    assert cfg.topics.odom == "/wheel/odom"  # flags touch only the session
    with pytest.raises(ValueError, match="zenoh.connect"):
        link_config(connect=["nowhere"])


@pytest.mark.parametrize(("perception", "path", "run"), [(20, 40, 20), (20, 7, 6), (5, 40, 5), (20, 1, 0),
                                                         (20, 0, 0), (0, 40, 0)])
def test_perception_runs_real_time_only_below_the_command_path(perception, path, run):
    cfg = config_from_dict({"perception": {"priority": perception}, "realtime": {"priority": path}})
    assert cfg.perception_priority == run
