"""ROS 2 Humble messages as CDR bytes, without a ROS install (rosbags typestore).

The robot speaks standard Humble types (geometry_msgs/Twist, nav_msgs/Odometry,
sensor_msgs/PointCloud2) plus two vendor packages whose definitions are kept in
``robot_link/msg/`` as ``<package>__<Type>.msg`` (flat, so they ship as package
data): zed_msgs (Stereolabs ZED ROS 2 wrapper) and scout_msgs (Agilex scout_ros2).

Every payload on the wire is the CDR serialization *with* its 4-byte encapsulation
header (``00 01 00 00`` = little-endian CDR), exactly what the zenoh-bridge-ros2dds
and rmw_zenoh put on zenoh.  Decoders never trust the bytes: anything that does not
parse, has trailing garbage, or carries non-finite numbers raises
:class:`MessageError` (a ``ValueError`` naming the message type and the field).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

MSG_DIR = Path(__file__).with_name("msg")
CDR_LE_HEADER = b"\x00\x01\x00\x00"

TWIST = "geometry_msgs/msg/Twist"
ODOMETRY = "nav_msgs/msg/Odometry"
POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
SCOUT_STATUS = "scout_msgs/msg/ScoutStatus"
OBJECTS_STAMPED = "zed_msgs/msg/ObjectsStamped"

# scout_ros2 / ugv_sdk vehicle_state values.
VEHICLE_STATE_NORMAL = 0
VEHICLE_STATE_ESTOP = 1
VEHICLE_STATE_EXCEPTION = 2

# ZED tracking_state values (zed_msgs/Object).
TRACKING_OFF, TRACKING_OK, TRACKING_SEARCHING, TRACKING_TERMINATE = 0, 1, 2, 3

# sensor_msgs/PointField datatype -> numpy scalar type.
_POINTFIELD_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


class MessageError(ValueError):
    """A payload that is not a valid message of the expected type."""


@lru_cache(maxsize=1)
def typestore():
    """The Humble typestore with zed_msgs and scout_msgs registered (built once)."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    extra: dict[str, Any] = {}
    for path in sorted(MSG_DIR.glob("*.msg")):
        package, _, name = path.stem.partition("__")
        if not name:
            raise ValueError(f"{path.name}: expected '<package>__<Type>.msg'")
        extra.update(get_types_from_msg(path.read_text(), f"{package}/msg/{name}"))
    store.register(extra)
    return store


def custom_types() -> tuple[str, ...]:
    """Names of the types defined by the .msg files shipped in robot_link/msg."""
    return tuple(
        f"{p.stem.partition('__')[0]}/msg/{p.stem.partition('__')[2]}"
        for p in sorted(MSG_DIR.glob("*.msg"))
    )


def dds_type_name(msgtype: str) -> str:
    """DDS-mangled name rmw uses for a ROS type: ``geometry_msgs::msg::dds_::Twist_``."""
    package, kind, name = msgtype.split("/")
    return f"{package}::{kind}::dds_::{name}_"


def T(msgtype: str):
    """The generated dataclass for ``msgtype`` (e.g. ``T(TWIST)(linear=..., angular=...)``)."""
    return typestore().types[msgtype]


def encode(msg: Any, msgtype: str) -> bytes:
    """CDR bytes (with the 00 01 00 00 header) of a typestore message object."""
    return bytes(typestore().serialize_cdr(msg, msgtype))


def decode(payload: bytes | bytearray | memoryview, msgtype: str) -> Any:
    """Parse CDR bytes into a typestore message object; :class:`MessageError` if malformed."""
    data = bytes(payload)
    if len(data) < 4:
        raise MessageError(f"{msgtype}: payload of {len(data)} bytes is shorter than the CDR header")
    if data[:4] != CDR_LE_HEADER:
        raise MessageError(f"{msgtype}: encapsulation header {data[:4].hex()} is not little-endian CDR (00010000)")
    try:
        # rosbags raises SerdeError for a size mismatch or a malformed field, and plain
        # struct/Index/Unicode errors for some garbage: all mean "not this message".
        return typestore().deserialize_cdr(data, msgtype)
    except Exception as exc:
        raise MessageError(f"{msgtype}: cannot parse payload ({type(exc).__name__}: {exc})") from exc


def _finite(msgtype: str, **values: float) -> None:
    for name, value in values.items():
        if not math.isfinite(value):
            raise MessageError(f"{msgtype}: field {name} is not finite ({value})")


# ---------------------------------------------------------------- time / header

def stamp_to_sec(stamp: Any) -> float:
    """builtin_interfaces/Time -> seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def sec_to_stamp(t: float):
    """seconds -> builtin_interfaces/Time (sec int32, nanosec uint32 in [0, 1e9))."""
    if not math.isfinite(t):
        raise ValueError(f"stamp: not finite ({t})")
    sec = math.floor(t)
    nanosec = int(round((t - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    if not -(2**31) <= sec < 2**31:
        raise ValueError(f"stamp: {t} s does not fit int32 seconds")
    return T("builtin_interfaces/msg/Time")(sec=int(sec), nanosec=nanosec)


def header(t: float, frame_id: str):
    return T("std_msgs/msg/Header")(stamp=sec_to_stamp(t), frame_id=frame_id)


# ---------------------------------------------------------------- Twist

def encode_twist(v: float, omega: float) -> bytes:
    """cmd_vel for a differential base: linear.x = v [m/s], angular.z = omega [rad/s]."""
    vec = T("geometry_msgs/msg/Vector3")
    return encode(T(TWIST)(linear=vec(x=float(v), y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=float(omega))), TWIST)


def decode_twist(payload: bytes) -> tuple[float, float]:
    """(linear.x, angular.z) of a Twist; the other components are ignored."""
    msg = decode(payload, TWIST)
    v, omega = float(msg.linear.x), float(msg.angular.z)
    _finite(TWIST, **{"linear.x": v, "angular.z": omega})
    return v, omega


# ---------------------------------------------------------------- Odometry

@dataclass(frozen=True)
class OdomSample:
    """Planar odometry: pose in ``frame_id`` (odom), velocity in ``child_frame_id`` (base_link).

    ``stamp`` header time [s]; ``x``, ``y`` [m]; ``theta`` yaw [rad] in (-π, π];
    ``v`` = twist.linear.x [m/s]; ``omega`` = twist.angular.z [rad/s].
    """

    stamp: float
    x: float
    y: float
    theta: float
    v: float
    omega: float
    frame_id: str = "odom"
    child_frame_id: str = "base_link"


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rotation about z) of a unit quaternion, in (-π, π]."""
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return math.pi if yaw == -math.pi else yaw


def encode_odometry(sample: OdomSample) -> bytes:
    """nav_msgs/Odometry with a yaw-only orientation and zero covariances."""
    half = 0.5 * sample.theta
    g = "geometry_msgs/msg/"
    pose = T(g + "PoseWithCovariance")(
        pose=T(g + "Pose")(
            position=T(g + "Point")(x=float(sample.x), y=float(sample.y), z=0.0),
            orientation=T(g + "Quaternion")(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half)),
        ),
        covariance=np.zeros(36, dtype=np.float64),
    )
    twist = T(g + "TwistWithCovariance")(
        twist=T(g + "Twist")(
            linear=T(g + "Vector3")(x=float(sample.v), y=0.0, z=0.0),
            angular=T(g + "Vector3")(x=0.0, y=0.0, z=float(sample.omega)),
        ),
        covariance=np.zeros(36, dtype=np.float64),
    )
    msg = T(ODOMETRY)(header=header(sample.stamp, sample.frame_id), child_frame_id=sample.child_frame_id,
                      pose=pose, twist=twist)
    return encode(msg, ODOMETRY)


def decode_odometry(payload: bytes) -> OdomSample:
    """Planar pose and body velocity of an Odometry; MessageError on a non-finite or non-unit pose."""
    msg = decode(payload, ODOMETRY)
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    _finite(ODOMETRY, **{"pose.position.x": p.x, "pose.position.y": p.y, "pose.orientation.x": q.x,
                         "pose.orientation.y": q.y, "pose.orientation.z": q.z, "pose.orientation.w": q.w,
                         "twist.linear.x": lin.x, "twist.angular.z": ang.z})
    norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
    if abs(norm - 1.0) > 1e-3:
        raise MessageError(f"{ODOMETRY}: field pose.orientation is not a unit quaternion (|q| = {norm:.6g})")
    return OdomSample(
        stamp=stamp_to_sec(msg.header.stamp), x=float(p.x), y=float(p.y),
        theta=yaw_from_quaternion(q.x / norm, q.y / norm, q.z / norm, q.w / norm),
        v=float(lin.x), omega=float(ang.z),
        frame_id=msg.header.frame_id, child_frame_id=msg.child_frame_id,
    )


# ---------------------------------------------------------------- ScoutStatus

@dataclass(frozen=True)
class ScoutStatusSample:
    """The fields of scout_msgs/ScoutStatus the link acts on."""

    stamp: float
    vehicle_state: int
    control_mode: int
    error_code: int
    battery_voltage: float
    linear_velocity: float
    angular_velocity: float

    @property
    def estop(self) -> bool:
        return self.vehicle_state == VEHICLE_STATE_ESTOP


def encode_scout_status(sample: ScoutStatusSample) -> bytes:
    s = "scout_msgs/msg/"
    actuator = [
        T(s + "ScoutActuatorState")(motor_id=i, rpm=0, current=0.0, pulse_count=0, driver_voltage=0.0,
                                     driver_temperature=0.0, motor_temperature=0, driver_state=0)
        for i in range(4)
    ]
    light = T(s + "ScoutLightState")
    msg = T(SCOUT_STATUS)(
        header=header(sample.stamp, "base_link"),
        linear_velocity=float(sample.linear_velocity), angular_velocity=float(sample.angular_velocity),
        vehicle_state=int(sample.vehicle_state), control_mode=int(sample.control_mode),
        error_code=int(sample.error_code), battery_voltage=float(sample.battery_voltage),
        actuator_states=actuator, light_control_enabled=False,
        front_light_state=light(mode=0, custom_value=0), rear_light_state=light(mode=0, custom_value=0),
    )
    return encode(msg, SCOUT_STATUS)


def decode_scout_status(payload: bytes) -> ScoutStatusSample:
    msg = decode(payload, SCOUT_STATUS)
    _finite(SCOUT_STATUS, battery_voltage=msg.battery_voltage, linear_velocity=msg.linear_velocity,
            angular_velocity=msg.angular_velocity)
    return ScoutStatusSample(
        stamp=stamp_to_sec(msg.header.stamp), vehicle_state=int(msg.vehicle_state),
        control_mode=int(msg.control_mode), error_code=int(msg.error_code),
        battery_voltage=float(msg.battery_voltage), linear_velocity=float(msg.linear_velocity),
        angular_velocity=float(msg.angular_velocity),
    )


# ---------------------------------------------------------------- zed_msgs/ObjectsStamped

@dataclass(frozen=True)
class CameraObjects:
    """One ZED ObjectsStamped as arrays, in the camera frame ``frame_id`` (N objects).

    The ZED wrapper's body tracker publishes in ``<cam>_left_camera_frame`` with
    ``label`` "Body_<id>" and ``label_id`` = the SDK's tracking id.
    ``stamp`` header time [s]; ``label_id`` (N,) int; ``label`` (N,) str; ``confidence`` (N,) in [0, 100];
    ``position`` / ``velocity`` (N, 3) [m], [m/s]; ``tracking_state`` (N,) int
    (0 OFF, 1 OK, 2 SEARCHING, 3 TERMINATE); ``dimensions`` (N, 3) [m];
    ``keypoints`` (N, 70, 3) skeleton_3d keypoints [m] (NaN where the SDK has none).
    """

    stamp: float
    frame_id: str
    label_id: np.ndarray
    label: tuple[str, ...]
    confidence: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    tracking_state: np.ndarray
    dimensions: np.ndarray
    keypoints: np.ndarray

    def __len__(self) -> int:
        return int(self.label_id.shape[0])

    @property
    def tracking_ok(self) -> np.ndarray:
        """(N,) bool: the SDK tracks the object (``tracking_state == OK``)."""
        return self.tracking_state == TRACKING_OK

    @property
    def is_person(self) -> np.ndarray:
        """(N,) bool: body tracking labels persons "Body_<id>", object detection "Person"."""
        return np.array([lb == "Person" or lb.startswith("Body_") for lb in self.label], dtype=bool)


def make_camera_objects(stamp: float, frame_id: str, position, *, velocity=None, label_id=None,
                        confidence=None, tracking_state=None, dimensions=None, label=None,
                        keypoints=None) -> CameraObjects:
    """Build CameraObjects from (N, 3) positions with defaults of the ZED body tracker
    (tracked persons labelled "Body_<id>", ids 0..N-1)."""
    pos = np.asarray(position, dtype=float).reshape(-1, 3)
    n = pos.shape[0]

    def arr(value, default, shape, dtype, name):
        out = np.asarray(default if value is None else value, dtype=dtype)
        out = np.broadcast_to(out, shape).copy() if out.shape != shape else out.copy()
        if out.shape != shape:
            raise ValueError(f"{name}: expected shape {shape}, got {out.shape}")
        return out

    ids = arr(label_id, np.arange(n), (n,), np.int64, "label_id")
    labels = tuple(label) if label is not None else tuple(f"Body_{i}" for i in ids)
    if len(labels) != n:
        raise ValueError(f"label: expected {n} labels, got {len(labels)}")
    return CameraObjects(
        stamp=float(stamp), frame_id=frame_id, label_id=ids, label=labels,
        confidence=arr(confidence, 90.0, (n,), float, "confidence"),
        position=pos.copy(),
        velocity=arr(velocity, 0.0, (n, 3), float, "velocity"),
        tracking_state=arr(tracking_state, TRACKING_OK, (n,), np.int64, "tracking_state"),
        dimensions=arr(dimensions, [0.5, 1.7, 0.3], (n, 3), float, "dimensions"),
        keypoints=arr(keypoints, np.nan, (n, 70, 3), float, "keypoints"),
    )


def _kp(cls, values: np.ndarray, dtype) -> list:
    return [cls(kp=np.ascontiguousarray(row, dtype=dtype)) for row in values]


def encode_objects(objs: CameraObjects) -> bytes:
    """ObjectsStamped of ``objs``; bounding boxes are axis-aligned boxes of ``dimensions``."""
    z = "zed_msgs/msg/"
    k2i, k2f, k3 = T(z + "Keypoint2Di"), T(z + "Keypoint2Df"), T(z + "Keypoint3D")
    corners_unit = np.array([[-1, -1, 1], [-1, 1, 1], [1, 1, 1], [1, -1, 1],
                             [-1, -1, -1], [-1, 1, -1], [1, 1, -1], [1, -1, -1]], dtype=float)
    out = []
    for i in range(len(objs)):
        box = objs.position[i] + 0.5 * corners_unit * objs.dimensions[i]
        kps = objs.keypoints[i]
        out.append(T(z + "Object")(
            label=objs.label[i], label_id=int(objs.label_id[i]), sublabel="",
            confidence=float(objs.confidence[i]),
            position=objs.position[i].astype(np.float32),
            position_covariance=np.zeros(6, dtype=np.float32),
            velocity=objs.velocity[i].astype(np.float32),
            tracking_available=True, tracking_state=int(objs.tracking_state[i]), action_state=0,
            bounding_box_2d=T(z + "BoundingBox2Di")(corners=_kp(k2i, np.zeros((4, 2)), np.uint32)),
            bounding_box_3d=T(z + "BoundingBox3D")(corners=_kp(k3, box, np.float32)),
            dimensions_3d=objs.dimensions[i].astype(np.float32),
            skeleton_available=bool(np.isfinite(kps).any()), body_format=1,
            head_bounding_box_2d=T(z + "BoundingBox2Df")(corners=_kp(k2f, np.zeros((4, 2)), np.float32)),
            head_bounding_box_3d=T(z + "BoundingBox3D")(corners=_kp(k3, np.zeros((8, 3)), np.float32)),
            head_position=np.zeros(3, dtype=np.float32),
            skeleton_2d=T(z + "Skeleton2D")(keypoints=_kp(k2f, np.zeros((70, 2)), np.float32)),
            skeleton_3d=T(z + "Skeleton3D")(keypoints=_kp(k3, kps, np.float32)),
        ))
    msg = T(OBJECTS_STAMPED)(header=header(objs.stamp, objs.frame_id), objects=out)
    return encode(msg, OBJECTS_STAMPED)


def decode_objects(payload: bytes) -> CameraObjects:
    """CameraObjects of an ObjectsStamped; MessageError if a position/velocity is non-finite."""
    msg = decode(payload, OBJECTS_STAMPED)
    objs = msg.objects
    n = len(objs)
    position = np.array([o.position for o in objs], dtype=float).reshape(n, 3)
    velocity = np.array([o.velocity for o in objs], dtype=float).reshape(n, 3)
    for name, a in (("position", position), ("velocity", velocity)):
        if not np.isfinite(a).all():
            raise MessageError(f"{OBJECTS_STAMPED}: field objects[].{name} is not finite")
    keypoints = np.array([[k.kp for k in o.skeleton_3d.keypoints] for o in objs], dtype=float).reshape(n, 70, 3)
    return CameraObjects(
        stamp=stamp_to_sec(msg.header.stamp), frame_id=msg.header.frame_id,
        label_id=np.array([o.label_id for o in objs], dtype=np.int64),
        label=tuple(o.label for o in objs),
        confidence=np.array([o.confidence for o in objs], dtype=float),
        position=position, velocity=velocity,
        tracking_state=np.array([o.tracking_state for o in objs], dtype=np.int64),
        dimensions=np.array([o.dimensions_3d for o in objs], dtype=float).reshape(n, 3),
        keypoints=keypoints,
    )


# ---------------------------------------------------------------- PointCloud2

# livox_ros_driver2 with xfer_format 0 (PointXYZRTLT): 26-byte packed points.
LIVOX_FIELDS: tuple[tuple[str, int, int], ...] = (
    ("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("intensity", 12, 7),
    ("tag", 16, 2), ("line", 17, 2), ("timestamp", 18, 8),
)
LIVOX_POINT_STEP = 26


def encode_pointcloud(stamp: float, frame_id: str, points, *, intensity=None, tag=None, line=None,
                      timestamp=None) -> bytes:
    """A Livox-layout PointCloud2 (height 1, width M) of (M, 3) ``points`` [m]."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    m = pts.shape[0]
    dtype = np.dtype({"names": [f[0] for f in LIVOX_FIELDS],
                      "formats": [_POINTFIELD_DTYPES[f[2]] for f in LIVOX_FIELDS],
                      "offsets": [f[1] for f in LIVOX_FIELDS], "itemsize": LIVOX_POINT_STEP})
    rec = np.zeros(m, dtype=dtype)
    rec["x"], rec["y"], rec["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    rec["intensity"] = 0.0 if intensity is None else intensity
    rec["tag"] = 0 if tag is None else tag
    rec["line"] = 0 if line is None else line
    rec["timestamp"] = stamp if timestamp is None else timestamp
    field = T("sensor_msgs/msg/PointField")
    fields = [field(name=n, offset=o, datatype=d, count=1) for n, o, d in LIVOX_FIELDS]
    msg = T(POINTCLOUD2)(
        header=header(stamp, frame_id), height=1, width=m, fields=fields, is_bigendian=False,
        point_step=LIVOX_POINT_STEP, row_step=LIVOX_POINT_STEP * m,
        data=np.frombuffer(rec.tobytes(), dtype=np.uint8), is_dense=True,
    )
    return encode(msg, POINTCLOUD2)


@dataclass(frozen=True)
class Cloud:
    """``points`` (M, 3) float64 [m] in ``frame_id``, non-finite points dropped."""

    stamp: float
    frame_id: str
    points: np.ndarray


def decode_pointcloud(payload: bytes) -> Cloud:
    """x, y, z of any PointCloud2 layout (offsets/datatypes read from its PointFields)."""
    msg = decode(payload, POINTCLOUD2)
    where = POINTCLOUD2
    by_name = {f.name: f for f in msg.fields}
    missing = [n for n in ("x", "y", "z") if n not in by_name]
    if missing:
        raise MessageError(f"{where}: field fields lacks {', '.join(missing)}")
    n_points = int(msg.height) * int(msg.width)
    step, row_step = int(msg.point_step), int(msg.row_step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if n_points and (step <= 0 or row_step < step * int(msg.width) or data.size < row_step * int(msg.height)):
        raise MessageError(f"{where}: field data has {data.size} bytes, too few for "
                           f"{msg.height}x{msg.width} points of {step} bytes (row_step {row_step})")
    order = ">" if msg.is_bigendian else "<"
    cols = []
    for name in ("x", "y", "z"):
        f = by_name[name]
        if f.datatype not in _POINTFIELD_DTYPES:
            raise MessageError(f"{where}: field fields[{name}].datatype {f.datatype} is unknown")
        dt = np.dtype(order + _POINTFIELD_DTYPES[f.datatype])
        if f.offset + dt.itemsize > step:
            raise MessageError(f"{where}: field fields[{name}].offset {f.offset} lies outside point_step {step}")
        rows = np.lib.stride_tricks.as_strided(
            data[f.offset:], shape=(int(msg.height), int(msg.width), dt.itemsize),
            strides=(row_step, step, 1), writeable=False) if n_points else np.zeros((0, 0, dt.itemsize), np.uint8)
        cols.append(np.ascontiguousarray(rows).reshape(-1, dt.itemsize).view(dt).reshape(-1).astype(float))
    pts = np.stack(cols, axis=1) if n_points else np.zeros((0, 3))
    pts = pts[np.isfinite(pts).all(axis=1)]
    return Cloud(stamp=stamp_to_sec(msg.header.stamp), frame_id=msg.header.frame_id, points=pts)


def encode_any(msgtype: str, **fields: Any) -> bytes:
    """Encode a message built from keyword fields (tests and tools)."""
    return encode(T(msgtype)(**fields), msgtype)
