"""ROS 2 Humble messages as CDR bytes, without a ROS install (rosbags typestore).

The robot speaks standard Humble types (geometry_msgs/Twist, nav_msgs/Odometry,
sensor_msgs/PointCloud2) plus two vendor packages whose definitions are kept in
``robot_link/ros/msg/`` as ``<package>__<Type>.msg`` (flat, so they ship as package
data): zed_msgs (Stereolabs ZED ROS 2 wrapper) and scout_msgs (Agilex scout_ros2).
This module holds the typestore, the generic codec and the robot base's own messages
(Twist, Odometry, ScoutStatus); the sensor messages (ZED ObjectsStamped, Livox
PointCloud2) are in ``robot_link.ros.msgs_sensors``. On the path from sensor to command,
Odometry is packed and parsed and cmd_vel's Twist packed with ``struct``, into the same
bytes as the typestore's (tested against it); everything else goes through the typestore.

Every payload on the wire is the CDR serialization *with* its 4-byte encapsulation
header, exactly what the zenoh-bridge-ros2dds and rmw_zenoh put on zenoh. Encoders write
``00 01 00 00`` (little-endian CDR, as Fast DDS does); decoders also take the 0-3
padding bytes that XTypes 1.3 writers (Cyclone DDS's own serializer, OpenDDS, newer
Fast-CDR) append and count in the header's last two bits (``00 01 00 01`` to
``00 01 00 03``). Decoders never trust the bytes: anything that does not parse, has
trailing garbage, or carries non-finite numbers raises
:class:`MessageError` (a ``ValueError`` naming the message type and the field).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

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
    end = _message_end(data, msgtype)
    try:
        # rosbags raises SerdeError for a size mismatch or a malformed field, and plain
        # struct/Index/Unicode errors for some garbage: all mean "not this message". It
        # bounds-checks every field, so padding announced but not there (the message
        # cut short by stripping it) fails here too. It also lets up to 3 unannounced
        # trailing bytes pass: the RTPS 4-byte alignment that Fast DDS (Humble) and
        # rmw_cyclonedds leave on a payload whose header says 00 01 00 00.
        return typestore().deserialize_cdr(data[:end], msgtype)
    except Exception as exc:
        raise _cannot_parse(msgtype, exc, len(data) - end) from exc


def _message_end(data: bytes, msgtype: str) -> int:
    """Where the message in ``data`` ends: its length less the padding its header announces.

    The header is ``00 01`` (plain CDR, little-endian) and two option bytes whose last two
    bits count the bytes appended to reach a multiple of 4 (DDS-XTypes 1.3 §7.6.3.1.2);
    like Cyclone DDS, the other option bits (reserved) are not interpreted."""
    if len(data) < 4:
        raise MessageError(f"{msgtype}: payload of {len(data)} bytes is shorter than the CDR header")
    if data[:2] != CDR_LE_HEADER[:2]:
        raise MessageError(f"{msgtype}: encapsulation header {data[:4].hex()} is not little-endian CDR (0001xxxx)")
    pad = data[3] & 0b11
    if len(data) - 4 < pad:
        raise MessageError(f"{msgtype}: encapsulation header {data[:4].hex()} announces {pad} padding bytes, "
                           f"the payload has {len(data) - 4} after it")
    return len(data) - pad


def _cannot_parse(msgtype: str, exc: Exception, pad: int) -> MessageError:
    cut = f" without the {pad} padding bytes its header announces" if pad else ""
    return MessageError(f"{msgtype}: cannot parse payload{cut} ({type(exc).__name__}: {exc})")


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
    sec, nanosec = stamp_parts(t)
    return T("builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec)


def stamp_parts(t: float) -> tuple[int, int]:
    """seconds -> (sec, nanosec) of builtin_interfaces/Time; ValueError if it does not fit."""
    if not math.isfinite(t):
        raise ValueError(f"stamp: not finite ({t})")
    sec = math.floor(t)
    nanosec = int(round((t - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    if not -(2**31) <= sec < 2**31:
        raise ValueError(f"stamp: {t} s does not fit int32 seconds")
    return int(sec), nanosec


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


# Odometry is on the path from sensor to command (the base encodes it, the link decodes it
# at 50 Hz), so it is packed and parsed directly: the typestore's codec costs ~40 µs each
# way hot and ~250 µs after an idle 10 ms; the bytes are the same (tested against it).
# Layout after the header: stamp (int32, uint32), frame_id and child_frame_id (uint32
# length with the NUL, the bytes, the NUL; each 4-aligned), then 85 float64, 8-aligned:
# pose position 3, orientation 4, covariance 36; twist linear 3, angular 3, covariance 36.
_STAMP = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_ODOM_FLOATS = struct.Struct("<85d")
_NO_COVARIANCE = (0.0,) * 36


def encode_odometry(sample: OdomSample) -> bytes:
    """nav_msgs/Odometry with a yaw-only orientation and zero covariances."""
    half = 0.5 * sample.theta
    body = bytearray(_STAMP.pack(*stamp_parts(sample.stamp)))
    for name in (sample.frame_id, sample.child_frame_id):
        raw = name.encode() + b"\x00"
        body += bytes(-len(body) % 4) + _U32.pack(len(raw)) + raw
    body += bytes(-len(body) % 8)
    body += _ODOM_FLOATS.pack(float(sample.x), float(sample.y), 0.0, 0.0, 0.0, math.sin(half), math.cos(half),
                              *_NO_COVARIANCE, float(sample.v), 0.0, 0.0, 0.0, 0.0, float(sample.omega),
                              *_NO_COVARIANCE)
    return CDR_LE_HEADER + bytes(body)


def decode_odometry(payload: bytes) -> OdomSample:
    """Planar pose and body velocity of an Odometry; MessageError on a non-finite or non-unit pose."""
    data = bytes(payload)
    # Odometry is always a multiple of 4 long, but a writer may still announce padding:
    # parse without it, so a name or the floats running into it is an error.
    end = _message_end(data, ODOMETRY)
    pad, data = len(data) - end, data[:end]
    try:
        sec, nanosec = _STAMP.unpack_from(data, 4)
        frame_id, at = _cdr_string(data, 12)
        child_frame_id, at = _cdr_string(data, at)
        at += -(at - 4) % 8
        if len(data) - at != _ODOM_FLOATS.size:
            raise ValueError(f"{len(data) - at} bytes of pose and twist, expected {_ODOM_FLOATS.size}")
        f = _ODOM_FLOATS.unpack_from(data, at)
    except (ValueError, struct.error) as exc:  # UnicodeDecodeError is a ValueError
        raise _cannot_parse(ODOMETRY, exc, pad) from exc
    x, y, (qx, qy, qz, qw), v, omega = f[0], f[1], f[3:7], f[43], f[48]
    _finite(ODOMETRY, **{"pose.position.x": x, "pose.position.y": y, "pose.orientation.x": qx,
                         "pose.orientation.y": qy, "pose.orientation.z": qz, "pose.orientation.w": qw,
                         "twist.linear.x": v, "twist.angular.z": omega})
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if abs(norm - 1.0) > 1e-3:
        raise MessageError(f"{ODOMETRY}: field pose.orientation is not a unit quaternion (|q| = {norm:.6g})")
    return OdomSample(stamp=sec + nanosec * 1e-9, x=x, y=y,
                      theta=yaw_from_quaternion(qx / norm, qy / norm, qz / norm, qw / norm),
                      v=v, omega=omega, frame_id=frame_id, child_frame_id=child_frame_id)


def _cdr_string(data: bytes, at: int) -> tuple[str, int]:
    """The CDR string at byte ``at`` of ``data`` (4-aligned from the end of the header) and the
    offset after it; ValueError unless its length and NUL terminator are in the payload."""
    at += -(at - 4) % 4
    (n,) = _U32.unpack_from(data, at)
    end = at + 4 + n
    if n == 0 or end > len(data) or data[end - 1] != 0:
        raise ValueError(f"string at byte {at} of length {n} does not fit a {len(data)}-byte payload")
    return data[at + 4:end - 1].decode(), end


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
