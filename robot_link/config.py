"""Robot link configuration (robot.toml) and the zenoh key expression of each topic.

Two key formats:

- ``bridge`` (zenoh-bridge-ros2dds): the ROS topic without its leading ``/``, under an
  optional namespace prefix: ``/cmd_vel`` -> ``cmd_vel`` or ``ns/cmd_vel``.
- ``rmw_zenoh`` (rmw_zenoh_cpp): ``<domain>/<topic>/<dds type>/<type hash>``, e.g.
  ``0/cmd_vel/geometry_msgs::msg::dds_::Twist_/TypeHashNotSupported`` on Humble
  (``RIHS01_<sha256>`` on Jazzy and later). Subscriptions use ``*`` for the hash so
  either distro matches.

No zenoh import here: this module is plain data, shared by the link, the emulator
and the console.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from robot_link.safety import Limits, SafetyConfig

DEFAULT_CONFIG = Path(__file__).with_name("robot.toml")
KEY_FORMATS = ("bridge", "rmw_zenoh")
GOAL_MODES = ("arm", "odom")
ZENOH_MODES = ("client", "peer", "router")
_TOPIC_RE = re.compile(r"^/?[A-Za-z_~][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")
_NS_RE = re.compile(r"^/?([A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*)?/?$")


@dataclass(frozen=True)
class ZenohSettings:
    """Session settings. With ``config_file`` (a zenoh JSON5 config) the file is the base
    and only the keys set here (not None) override it; without, None means the default
    below. ``multicast_scouting`` stays off unless set (here or in the file)."""

    mode: str | None = "client"
    connect: tuple[str, ...] | None = ("tcp/127.0.0.1:7447",)
    listen: tuple[str, ...] | None = ()
    multicast_scouting: bool | None = False
    config_file: str = ""

    def __post_init__(self) -> None:
        if self.mode is not None and self.mode not in ZENOH_MODES:
            raise ValueError(f"zenoh.mode: expected one of {ZENOH_MODES}, got {self.mode!r}")
        for name in ("connect", "listen"):
            for ep in getattr(self, name) or ():
                if not isinstance(ep, str) or "/" not in ep:
                    raise ValueError(f"zenoh.{name}: endpoint {ep!r} is not '<proto>/<address>'")
        if self.multicast_scouting is not None and not isinstance(self.multicast_scouting, bool):
            raise ValueError(f"zenoh.multicast_scouting: expected true/false, got {self.multicast_scouting!r}")
        if not self.config_file and (self.mode or "client") == "client" and not self.connect \
                and not self.multicast_scouting:
            raise ValueError("zenoh.connect: client mode needs an endpoint (or multicast_scouting)")

    def resolved(self) -> dict[str, Any]:
        """The zenoh config keys to set (JSON values), file-less defaults filled in."""
        out: dict[str, Any] = {}
        defaults = {} if self.config_file else {"mode": "client", "connect/endpoints": ["tcp/127.0.0.1:7447"],
                                                "listen/endpoints": [], "scouting/multicast/enabled": False}
        values = {"mode": self.mode, "connect/endpoints": None if self.connect is None else list(self.connect),
                  "listen/endpoints": None if self.listen is None else list(self.listen),
                  "scouting/multicast/enabled": self.multicast_scouting}
        for key, value in values.items():
            if value is not None:
                out[key] = value
            elif key in defaults:
                out[key] = defaults[key]
        return out


@dataclass(frozen=True)
class RosSettings:
    key_format: str = "bridge"
    namespace: str = ""
    domain_id: int = 0
    rmw_distro: str = "humble"

    def __post_init__(self) -> None:
        if self.key_format not in KEY_FORMATS:
            raise ValueError(f"ros.key_format: expected one of {KEY_FORMATS}, got {self.key_format!r}")
        if not _NS_RE.match(self.namespace):
            raise ValueError(f"ros.namespace: {self.namespace!r} is not a ROS namespace")
        if not _int_in(self.domain_id, 0, 232):
            raise ValueError(f"ros.domain_id: expected an integer in [0, 232], got {self.domain_id!r}")


@dataclass(frozen=True)
class TopicSettings:
    cmd_vel: str = "/cmd_vel"
    odom: str = "/odom"
    scout_status: str = "/scout_status"
    lidar: str = "/livox/lidar"
    camera_suffix: str = "/zed_node/body_trk/skeletons"

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            probe = "/cam" + value if f.name == "camera_suffix" else value
            if not isinstance(value, str) or not _TOPIC_RE.match(probe):
                raise ValueError(f"topics.{f.name}: {value!r} is not a valid ROS topic name")


@dataclass(frozen=True)
class CameraExtrinsics:
    """A camera in base_link: origin ``x, y, z`` [m], ``yaw`` [rad] (CCW), horizontal ``fov`` [rad]."""

    name: str
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    yaw: float = 0.0
    fov: float = math.radians(114.0)

    def __post_init__(self) -> None:
        if not re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", self.name):
            raise ValueError(f"cameras.name: {self.name!r} is not a valid ROS name")
        for n in ("x", "y", "z", "yaw", "fov"):
            if not math.isfinite(getattr(self, n)):
                raise ValueError(f"cameras[{self.name}].{n}: not finite")
        if not 0.0 < self.fov < 2 * math.pi:
            raise ValueError(f"cameras[{self.name}].fov: expected (0, 360) degrees")


@dataclass(frozen=True)
class LidarExtrinsics:
    x: float = 0.0
    y: float = 0.0
    z: float = 0.45
    yaw: float = 0.0


def _int_in(value: Any, lo: int, hi: int) -> bool:
    """An integer in [lo, hi], and not a bool (TOML's true is no domain, niceness or priority)."""
    return isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi


@dataclass(frozen=True)
class PerceptionSettings:
    """``process``: run perception in a child process (``robot_link.perception.process``),
    so lidar processing never holds the GIL against the control loop; ``nice``: that
    process's niceness increment (0-19; higher yields the CPU to the control loop sooner,
    but starves perception sooner on a machine loaded by other work); ``priority``: its
    SCHED_FIFO priority (1-98, 0: off), kept below ``[realtime] priority`` so the command
    path still preempts it, above every ordinary process so a CPU hog cannot starve it (the
    niceness then no longer matters); ``LinkConfig.perception_priority`` is the one run."""

    process: bool = True
    nice: int = 5
    priority: int = 20

    def __post_init__(self) -> None:
        if not isinstance(self.process, bool):
            raise ValueError(f"perception.process: expected true or false, got {self.process!r}")
        if not _int_in(self.nice, 0, 19):
            raise ValueError(f"perception.nice: expected an integer 0..19, got {self.nice!r}")
        if not _int_in(self.priority, 0, 98):
            raise ValueError(f"perception.priority: expected an integer 0..98 (0: off), got {self.priority!r}")


@dataclass(frozen=True)
class RealtimeSettings:
    """``priority``: the SCHED_FIFO priority (1-99; 0: off) of the sensor-to-command path's
    threads (``robot_link.realtime``); 40 sits below the kernel's threaded interrupts (50)."""

    priority: int = 40

    def __post_init__(self) -> None:
        if not _int_in(self.priority, 0, 99):
            raise ValueError(f"realtime.priority: expected an integer 0..99 (0: off), got {self.priority!r}")


@dataclass(frozen=True)
class TrialSettings:
    """``goal``: where a trial's goal sits in the odom frame (``app.lab.trial_world``): ``"odom"``
    keeps the scenario's goal fixed there (odometry reset at the start mark); ``"arm"``
    re-anchors it to the robot's pose at each arm, odometry drift traded for the heading
    the robot was parked at (1° is 0.5 m sideways at 30 m)."""

    goal: str = "odom"

    def __post_init__(self) -> None:
        if self.goal not in GOAL_MODES:
            raise ValueError(f"trial.goal: expected \"arm\" (re-anchored at each arm) or \"odom\" "
                             f"(fixed in the odom frame), got {self.goal!r}")


def _default_cameras() -> tuple[CameraExtrinsics, ...]:
    return (
        CameraExtrinsics("zed_left", 0.20, 0.06, 0.80, math.radians(33.0)),
        CameraExtrinsics("zed_right", 0.20, -0.06, 0.80, math.radians(-33.0)),
    )


@dataclass(frozen=True)
class LinkConfig:
    """Everything robot.toml holds."""

    zenoh: ZenohSettings = field(default_factory=ZenohSettings)
    ros: RosSettings = field(default_factory=RosSettings)
    topics: TopicSettings = field(default_factory=TopicSettings)
    cameras: tuple[CameraExtrinsics, ...] = field(default_factory=_default_cameras)
    lidar: LidarExtrinsics = field(default_factory=LidarExtrinsics)
    limits: Limits = field(default_factory=Limits)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    perception: PerceptionSettings = field(default_factory=PerceptionSettings)
    realtime: RealtimeSettings = field(default_factory=RealtimeSettings)
    trial: TrialSettings = field(default_factory=TrialSettings)

    def __post_init__(self) -> None:
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise ValueError(f"cameras.name: duplicate camera names {names}")

    @property
    def perception_priority(self) -> int:
        """The perception process's SCHED_FIFO priority as run: ``[perception] priority``,
        at most one below ``[realtime] priority``, and 0 (ordinary, niced) when the command
        path is not real-time itself: perception must never preempt it."""
        return min(self.perception.priority, self.realtime.priority - 1) if self.realtime.priority > 1 else 0

    def camera_topic(self, camera: str | CameraExtrinsics) -> str:
        name = camera if isinstance(camera, str) else camera.name
        return f"/{name}{self.topics.camera_suffix}"

    def with_zenoh(self, **changes: Any) -> LinkConfig:
        """Copy with some zenoh settings replaced (e.g. ``mode="peer", listen=(...)``)."""
        return replace(self, zenoh=replace(self.zenoh, **changes))

    def with_zenoh_file(self, path: str | Path) -> LinkConfig:
        """Use a zenoh JSON5 config file as is (``--zenoh-config FILE``): its mode and
        endpoints win over robot.toml's."""
        p = Path(path)
        if not p.is_file():
            raise ValueError(f"zenoh.config_file: {p} is not a readable file")
        return replace(self, zenoh=ZenohSettings(mode=None, connect=None, listen=None, multicast_scouting=None,
                                                 config_file=str(p)))

    def with_ros(self, **changes: Any) -> LinkConfig:
        return replace(self, ros=replace(self.ros, **changes))


# ---------------------------------------------------------------- loading

def _section(data: Mapping[str, Any], name: str, cls, rename: Mapping[str, str] | None = None, **kw):
    raw = dict(data.get(name, {}))
    if not isinstance(raw, dict):
        raise ValueError(f"{name}: expected a table")
    known = {f.name for f in fields(cls)} | set(rename or {})
    unknown = sorted(set(raw) - known)
    if unknown:
        raise ValueError(f"{name}.{unknown[0]}: unknown key (known: {', '.join(sorted(known))})")
    args: dict[str, Any] = {}
    for key, value in raw.items():
        target = (rename or {}).get(key, key)
        if key in (rename or {}):
            value = math.radians(_number(value, f"{name}.{key}"))
        elif isinstance(value, list):
            value = tuple(value)
        args[target] = value
    args.update(kw)
    try:
        return cls(**args)
    except TypeError as exc:
        raise ValueError(f"{name}: {exc}") from exc


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{where}: expected a number, got {value!r}")
    return float(value)


def config_from_dict(data: Mapping[str, Any]) -> LinkConfig:
    """LinkConfig from parsed TOML; ValueError naming the offending key."""
    top = {"zenoh", "ros", "topics", "cameras", "lidar", "limits", "safety", "perception", "realtime", "trial"}
    unknown = sorted(set(data) - top)
    if unknown:
        raise ValueError(f"{unknown[0]}: unknown section (known: {', '.join(sorted(top))})")
    cameras = _default_cameras()
    if "cameras" in data:
        raw = data["cameras"]
        if not isinstance(raw, list) or not raw:
            raise ValueError("cameras: expected a non-empty array of tables [[cameras]]")
        cameras = tuple(
            _section({"cameras": c}, "cameras", CameraExtrinsics, {"yaw_deg": "yaw", "fov_deg": "fov"})
            for c in raw
        )
    for name in ("limits", "safety", "lidar"):
        for key, value in dict(data.get(name, {})).items():
            if key != "yaw_deg":
                _number(value, f"{name}.{key}")
    return LinkConfig(
        zenoh=_section(data, "zenoh", ZenohSettings),
        ros=_section(data, "ros", RosSettings),
        topics=_section(data, "topics", TopicSettings),
        cameras=cameras,
        lidar=_section(data, "lidar", LidarExtrinsics, {"yaw_deg": "yaw"}),
        limits=_section(data, "limits", Limits),
        safety=_section(data, "safety", SafetyConfig),
        perception=_section(data, "perception", PerceptionSettings),
        realtime=_section(data, "realtime", RealtimeSettings),
        trial=_section(data, "trial", TrialSettings),
    )


def link_config(robot_config: str | Path | None = None, zenoh_config: str | Path | None = None,
                **zenoh: Any) -> LinkConfig:
    """robot.toml (the packaged one when None), then a zenoh JSON5 file in place of its
    session settings, then ``zenoh`` overrides that are not None (``mode``, ``connect``,
    ``listen``: the command-line flags, which win over both)."""
    cfg = load_config(robot_config)
    if zenoh_config:
        cfg = cfg.with_zenoh_file(zenoh_config)
    changes = {k: (tuple(v) if isinstance(v, list) else v) for k, v in zenoh.items() if v is not None}
    return cfg.with_zenoh(**changes) if changes else cfg


def load_config(path: str | Path | None = None) -> LinkConfig:
    """Read robot.toml (the packaged default when ``path`` is None)."""
    p = Path(path) if path is not None else DEFAULT_CONFIG
    try:
        text = p.read_text()
    except OSError as exc:
        raise ValueError(f"robot config {p}: cannot read ({exc.strerror})") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"robot config {p}: {exc}") from exc
    return config_from_dict(data)


# ---------------------------------------------------------------- key expressions

def ros_name(topic: str, namespace: str = "") -> str:
    """``/ns`` + ``/topic`` -> ``ns/topic`` (no leading/trailing slash)."""
    parts = [namespace.strip("/"), topic.strip("/")]
    return "/".join(p for p in parts if p)


def type_hash(msgtype: str, distro: str) -> str:
    """rmw_zenoh's type-hash chunk: Humble has none; later distros use RIHS01."""
    if distro.lower() == "humble":
        return "TypeHashNotSupported"
    from robot_link.ros.msgs import typestore  # heavy import only when needed

    return typestore().hash_rihs01(msgtype)


def key_expr(topic: str, msgtype: str, ros: RosSettings, *, subscribe: bool = False) -> str:
    """The zenoh key expression carrying ``topic`` of type ``msgtype``."""
    if not _TOPIC_RE.match(topic):
        raise ValueError(f"topic: {topic!r} is not a valid ROS topic name")
    name = ros_name(topic, ros.namespace)
    if ros.key_format == "bridge":
        return name
    from robot_link.ros.msgs import dds_type_name

    hash_chunk = "*" if subscribe else type_hash(msgtype, ros.rmw_distro)
    return f"{ros.domain_id}/{name}/{dds_type_name(msgtype)}/{hash_chunk}"


def input_keys(cfg: LinkConfig, *, subscribe: bool) -> dict[str, str]:
    """The key expression of every robot-to-pedsafe input by its name (``odom``,
    ``scout_status``, ``lidar`` and each camera's name): as the link subscribes
    (``subscribe=True``) or as the robot publishes."""
    from robot_link.ros import msgs  # the ROS type names; msgs is heavy, this module is plain data

    ros, t = cfg.ros, cfg.topics
    return {"odom": key_expr(t.odom, msgs.ODOMETRY, ros, subscribe=subscribe),
            "scout_status": key_expr(t.scout_status, msgs.SCOUT_STATUS, ros, subscribe=subscribe),
            "lidar": key_expr(t.lidar, msgs.POINTCLOUD2, ros, subscribe=subscribe),
            **{c.name: key_expr(cfg.camera_topic(c), msgs.OBJECTS_STAMPED, ros, subscribe=subscribe)
               for c in cfg.cameras}}
