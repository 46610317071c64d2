"""ROS 2 Humble messages as CDR bytes, without a ROS install (rosbags typestore).

The robot speaks standard Humble types (geometry_msgs/Twist, nav_msgs/Odometry,
sensor_msgs/PointCloud2) plus two vendor packages whose definitions are kept in
``robot_link/msg/`` as ``<package>__<Type>.msg`` (flat, so they ship as package
data): zed_msgs (Stereolabs ZED ROS 2 wrapper) and scout_msgs (Agilex scout_ros2).
This module holds the typestore, the generic codec and the robot base's own messages
(Twist, Odometry, ScoutStatus); the sensor messages (ZED ObjectsStamped, Livox
PointCloud2) are in ``robot_link.msgs_sensors``.

Every payload on the wire is the CDR serialization *with* its 4-byte encapsulation
header (``00 01 00 00`` = little-endian CDR), exactly what the zenoh-bridge-ros2dds
and rmw_zenoh put on zenoh.  Decoders never trust the bytes: anything that does not
parse, has trailing garbage, or carries non-finite numbers raises
:class:`MessageError` (a ``ValueError`` naming the message type and the field).
"""

from __future__ import annotations

import math
import struct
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

# Twist is two Vector3 of float64: fixed layout, no padding after the 4-byte header.
_TWIST_CDR = struct.Struct("<4s6d")


def encode_twist(v: float, omega: float) -> bytes:
    """cmd_vel for a differential base: linear.x = v [m/s], angular.z = omega [rad/s].

    Packed directly (the same bytes as ``encode`` of the typestore's Twist, tested): it is
    on the path from sensor to command, and the generic serializer costs 15-40 µs."""
    return _TWIST_CDR.pack(CDR_LE_HEADER, float(v), 0.0, 0.0, 0.0, 0.0, float(omega))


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


def encode_any(msgtype: str, **fields: Any) -> bytes:
    """Encode a message built from keyword fields (tests and tools)."""
    return encode(T(msgtype)(**fields), msgtype)
