"""A trial as ROS 2 messages in one MCAP file, for Foxglove and ``ros2 bag play``.

Written with the ``mcap`` library in the ROS 2 profile (schemas in ``ros2msg``, messages
in ``cdr``: what rosbag2's own MCAP storage writes, so ``ros2 bag play -s mcap`` and
Foxglove open it); the message bytes and schema texts come from the rosbags typestore
(robot_link.ros.msgs), the same codec the robot link uses. One message per 50 Hz tick on:

- ``/odom`` nav_msgs/Odometry and ``/tf`` (odom -> base_link), the robot;
- ``/cmd_vel`` geometry_msgs/Twist, the command the navigator sent;
- ``/pedsafe/pedestrians`` visualization_msgs/MarkerArray: the pedestrians the metrics use
  (spheres, with a velocity arrow) and what perception tracked (smaller spheres);
- ``/pedsafe/forces`` MarkerArray: the total force F and the desired force f_des as arrows
  from the robot (1 cm per N), in the live view's colours;
- ``/pedsafe/walls`` MarkerArray (at the first tick) and ``/pedsafe/trial`` std_msgs/String
  (the trial's metadata as JSON, at the first tick), both offered transient-local so a late
  subscriber of ``ros2 bag play`` still gets them; the metadata is also an MCAP metadata
  record ``pedsafe``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import IO, Any

import numpy as np

from robot_link.ros import msgs

TOPICS = {"/odom": msgs.ODOMETRY, "/tf": "tf2_msgs/msg/TFMessage", "/cmd_vel": msgs.TWIST,
          "/pedsafe/pedestrians": "visualization_msgs/msg/MarkerArray",
          "/pedsafe/forces": "visualization_msgs/msg/MarkerArray",
          "/pedsafe/walls": "visualization_msgs/msg/MarkerArray", "/pedsafe/trial": "std_msgs/msg/String"}
LATCHED = ("/pedsafe/walls", "/pedsafe/trial")
NEWTON_TO_M = 0.01  # force arrows: 1 cm per newton
# rosbag2's QoS metadata (YAML) for a transient-local (latched) and a default topic.
_QOS = ("- history: 3\n  depth: 0\n  reliability: 1\n  durability: {d}\n  deadline:\n    sec: 2147483647\n"
        "    nsec: 4294967295\n  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n"
        "  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n"
        "  avoid_ros_namespace_conventions: false\n")
COLORS = {"total": (20, 20, 20), "desired": (46, 160, 67), "ped": (230, 120, 20), "tracked": (140, 80, 200),
          "wall": (90, 90, 90)}


def _t(name: str):
    return msgs.T(name)


def _color(rgb: tuple[int, int, int], a: float = 1.0):
    return _t("std_msgs/msg/ColorRGBA")(r=rgb[0] / 255, g=rgb[1] / 255, b=rgb[2] / 255, a=a)


def _point(x: float, y: float, z: float = 0.0):
    return _t("geometry_msgs/msg/Point")(x=float(x), y=float(y), z=float(z))


def _pose(x: float = 0.0, y: float = 0.0, yaw: float = 0.0):
    q = _t("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
    return _t("geometry_msgs/msg/Pose")(position=_point(x, y), orientation=q)


def _marker(stamp: float, ns: str, mid: int, kind: int, *, pose=None, scale=(0.1, 0.1, 0.1), rgb=(0, 0, 0),
            points=(), alpha: float = 1.0):
    return _t("visualization_msgs/msg/Marker")(
        header=msgs.header(stamp, "odom"), ns=ns, id=mid, type=kind, action=0,
        pose=pose if pose is not None else _pose(), scale=_t("geometry_msgs/msg/Vector3")(
            x=float(scale[0]), y=float(scale[1]), z=float(scale[2])),
        color=_color(rgb, alpha), lifetime=_t("builtin_interfaces/msg/Duration")(sec=0, nanosec=0),
        frame_locked=False, points=list(points), colors=[], texture_resource="",
        texture=_t("sensor_msgs/msg/CompressedImage")(header=msgs.header(stamp, ""), format="",
                                                      data=np.zeros(0, np.uint8)),
        uv_coordinates=[], text="", mesh_resource="",
        mesh_file=_t("visualization_msgs/msg/MeshFile")(filename="", data=np.zeros(0, np.uint8)),
        mesh_use_embedded_materials=False)


def _delete_all(stamp: float):
    m = _marker(stamp, "", 0, 0)
    m.action = 3  # DELETEALL: the pedestrians of the previous tick go, not only those re-sent
    return m


def _array(markers: list):
    return msgs.encode(_t("visualization_msgs/msg/MarkerArray")(markers=markers), "visualization_msgs/msg/MarkerArray")


def trial_messages(series: dict[str, Any], t0: float) -> list[tuple[str, float, bytes]]:
    """``(topic, time [s since the epoch], CDR)`` of every message, in time order; ``t0`` the
    trial's start [s since the epoch]; ``series`` a trial's arrays (app.store.series)."""
    t = np.asarray(series["t"], float)
    xy, th = np.asarray(series["robot_xy"], float), np.asarray(series["robot_theta"], float)
    v, w = np.asarray(series["robot_v"], float), np.asarray(series["robot_omega"], float)
    vc, wc = np.asarray(series["v_cmd"], float), np.asarray(series["omega_cmd"], float)
    ped, pvel = np.asarray(series["ped_xy"], float), np.asarray(series["ped_vel"], float)
    tracked = np.asarray(series.get("tracked_xy", np.zeros((t.size, 0, 2))), float)
    force, f_des = np.asarray(series["force"], float), np.asarray(series["f_des"], float)
    meta = series.get("meta", {})
    out: list[tuple[str, float, bytes]] = []
    walls = np.asarray(series["walls"], float).reshape(-1, 2, 2)
    first = t0 + float(t[0]) if t.size else t0
    out.append(("/pedsafe/trial", first, msgs.encode_any("std_msgs/msg/String", data=json.dumps(meta, default=str))))
    out.append(("/pedsafe/walls", first, _array([_marker(first, "walls", 0, 5, scale=(0.05, 0, 0), rgb=COLORS["wall"],
                                                          points=[_point(*p) for seg in walls for p in seg])])))
    tf_type, ts_type = _t("tf2_msgs/msg/TFMessage"), _t("geometry_msgs/msg/TransformStamped")
    for i in range(t.size):
        stamp = t0 + float(t[i])
        x, y, yaw = float(xy[i, 0]), float(xy[i, 1]), float(th[i])
        out.append(("/odom", stamp, msgs.encode_odometry(msgs.OdomSample(stamp, x, y, yaw, float(v[i]), float(w[i])))))
        tf = ts_type(header=msgs.header(stamp, "odom"), child_frame_id="base_link",
                     transform=_t("geometry_msgs/msg/Transform")(
                         translation=_t("geometry_msgs/msg/Vector3")(x=x, y=y, z=0.0),
                         rotation=_pose(0, 0, yaw).orientation))
        out.append(("/tf", stamp, msgs.encode(tf_type(transforms=[tf]), "tf2_msgs/msg/TFMessage")))
        out.append(("/cmd_vel", stamp, msgs.encode_twist(float(vc[i]), float(wc[i]))))
        peds = [_delete_all(stamp)]
        for j in range(ped.shape[1]):
            p, u = ped[i, j], pvel[i, j]
            if not np.isfinite(p).all():
                continue
            peds.append(_marker(stamp, "pedestrians", j, 2, pose=_pose(*p), scale=(0.5, 0.5, 1.7), rgb=COLORS["ped"],
                                alpha=0.8))
            if np.isfinite(u).all():
                peds.append(_marker(stamp, "velocity", j, 0, scale=(0.05, 0.1, 0.1), rgb=COLORS["ped"],
                                    points=[_point(*p, 1.0), _point(*(p + u), 1.0)]))
        for j in range(tracked.shape[1] if tracked.ndim == 3 else 0):
            p = tracked[i, j]
            if np.isfinite(p).all():
                peds.append(_marker(stamp, "tracked", j, 2, pose=_pose(*p), scale=(0.25, 0.25, 0.25),
                                    rgb=COLORS["tracked"]))
        out.append(("/pedsafe/pedestrians", stamp, _array(peds)))
        arrows = [_delete_all(stamp)]
        for k, (name, f) in enumerate((("total", force[i]), ("desired", f_des[i]))):
            if np.isfinite(f).all():
                tip = _point(x + NEWTON_TO_M * f[0], y + NEWTON_TO_M * f[1], 0.3)
                arrows.append(_marker(stamp, name, k, 0, scale=(0.04, 0.08, 0.1), rgb=COLORS[name],
                                      points=[_point(x, y, 0.3), tip]))
        out.append(("/pedsafe/forces", stamp, _array(arrows)))
    return out


def write_trial_mcap(dest: str | Path | IO[bytes], series: dict[str, Any], t0: float,
                     extra_meta: dict[str, Any] | None = None) -> dict[str, int]:
    """Write the trial to ``dest`` (a path or a binary file); the message count per topic."""
    from mcap.writer import CompressionType, Writer

    store = msgs.typestore()
    fh = open(dest, "wb") if isinstance(dest, (str, Path)) else dest  # noqa: SIM115 (closed below if ours)
    counts = {topic: 0 for topic in TOPICS}
    try:
        writer = Writer(fh, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="pedsafe")
        channels = {}
        for topic, msgtype in TOPICS.items():
            sid = writer.register_schema(name=msgtype, encoding="ros2msg",
                                         data=store.generate_msgdef(msgtype, ros_version=2)[0].encode())
            qos = _QOS.format(d=1 if topic in LATCHED else 2)
            channels[topic] = writer.register_channel(topic=topic, message_encoding="cdr", schema_id=sid,
                                                      metadata={"offered_qos_profiles": qos})
        for seq, (topic, stamp, data) in enumerate(trial_messages(series, t0)):
            ns = int(round(stamp * 1e9))
            writer.add_message(channels[topic], log_time=ns, data=data, publish_time=ns, sequence=seq)
            counts[topic] += 1
        meta = {k: json.dumps(v, default=str) for k, v in {**series.get("meta", {}), **(extra_meta or {})}.items()}
        writer.add_metadata("pedsafe", meta)
        writer.finish()
    finally:
        if fh is not dest:
            fh.close()
    return counts
