"""CDR encodings of every message the link speaks, checked against hand-built bytes.

The expected bytes are written here with struct and a 10-line CDR writer (XCDR1 little
endian: each primitive aligned to its size, counted from the end of the 4-byte
encapsulation header), independent of rosbags.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robot_link.ros import msgs, msgs_sensors
from robot_link.ros.msgs import MessageError

HDR = b"\x00\x01\x00\x00"


class Cdr:
    """Minimal little-endian CDR writer for expected byte strings."""

    def __init__(self) -> None:
        self.buf = bytearray()

    def _align(self, n: int) -> None:
        self.buf += b"\x00" * (-len(self.buf) % n)

    def put(self, fmt: str, *values) -> Cdr:
        size = struct.calcsize("<" + fmt[0])
        for v in values:
            self._align(size)
            self.buf += struct.pack("<" + fmt, v)
        return self

    def string(self, s: str) -> Cdr:
        raw = s.encode() + b"\x00"
        self.put("I", len(raw))
        self.buf += raw
        return self

    def done(self) -> bytes:
        return HDR + bytes(self.buf)


# ------------------------------------------------------------------ Twist

def test_twist_bytes_are_header_plus_six_little_endian_doubles():
    expected = HDR + struct.pack("<6d", 1.25, 0.0, 0.0, 0.0, 0.0, -0.5)
    assert msgs.encode_twist(1.25, -0.5) == expected
    assert len(expected) == 52


def test_twist_decodes_hand_built_bytes_and_ignores_other_axes():
    payload = HDR + struct.pack("<6d", 0.8, 0.1, 0.2, 0.3, 0.4, 1.1)
    assert msgs.decode_twist(payload) == (0.8, 1.1)


@given(st.floats(allow_nan=False, allow_infinity=False), st.floats(allow_nan=False, allow_infinity=False))
def test_twist_round_trip_is_exact(v, omega):
    assert msgs.decode_twist(msgs.encode_twist(v, omega)) == (v, omega)
    # The packed bytes are the typestore serializer's (rosbags) for the same message.
    vec = msgs.T("geometry_msgs/msg/Vector3")
    msg = msgs.T(msgs.TWIST)(linear=vec(x=v, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=omega))
    assert msgs.encode_twist(v, omega) == msgs.encode(msg, msgs.TWIST)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_twist_with_non_finite_component_is_rejected(bad):
    payload = HDR + struct.pack("<6d", bad, 0, 0, 0, 0, 0)
    with pytest.raises(MessageError, match="linear.x"):
        msgs.decode_twist(payload)


# ------------------------------------------------------------------ Odometry

def odom_bytes(sec, nsec, frame, child, x, y, qz, qw, v, w) -> bytes:
    c = Cdr().put("i", sec).put("I", nsec).string(frame).string(child)
    c.put("d", x, y, 0.0, 0.0, 0.0, qz, qw).put("d", *([0.0] * 36))
    c.put("d", v, 0.0, 0.0, 0.0, 0.0, w).put("d", *([0.0] * 36))
    return c.done()


def test_odometry_layout_matches_hand_built_cdr():
    theta = 0.75
    sample = msgs.OdomSample(stamp=1700000000.25, x=1.5, y=-2.0, theta=theta, v=0.4, omega=-0.1)
    expected = odom_bytes(1700000000, 250_000_000, "odom", "base_link", 1.5, -2.0,
                          math.sin(theta / 2), math.cos(theta / 2), 0.4, -0.1)
    got = msgs.encode_odometry(sample)
    assert got == expected
    # Header: sec at 4, nanosec at 8, frame_id length (incl. NUL) at 12, chars at 16.
    assert struct.unpack_from("<iII", got, 4) == (1700000000, 250_000_000, 5)
    assert got[16:21] == b"odom\x00"
    # child_frame_id realigned to 4 (offset 24 after the header's 4 bytes), pose to 8.
    assert struct.unpack_from("<I", got, 4 + 20)[0] == len("base_link") + 1
    assert struct.unpack_from("<d", got, 4 + 40)[0] == 1.5


def test_odometry_decode_of_hand_built_bytes():
    # A 90° yaw, from a quaternion built by hand, in a frame named by the driver.
    payload = odom_bytes(12, 500, "odom", "base_footprint", 3.0, 4.0, math.sqrt(0.5), math.sqrt(0.5), 1.0, 0.5)
    o = msgs.decode_odometry(payload)
    assert (o.x, o.y, o.v, o.omega) == (3.0, 4.0, 1.0, 0.5)
    assert o.theta == pytest.approx(math.pi / 2, abs=1e-12)
    assert o.stamp == pytest.approx(12 + 500e-9, abs=1e-12)
    assert (o.frame_id, o.child_frame_id) == ("odom", "base_footprint")


@given(st.floats(-math.pi, math.pi, exclude_min=True))
def test_odometry_yaw_round_trip(theta):
    o = msgs.decode_odometry(msgs.encode_odometry(msgs.OdomSample(0.0, 0.0, 0.0, theta, 0.0, 0.0)))
    assert math.isclose(o.theta, theta, abs_tol=1e-9) or math.isclose(abs(o.theta), math.pi, abs_tol=1e-9)
    assert -math.pi < o.theta <= math.pi


def _typestore_odometry(stamp, frame, child, x, y, theta, v, omega, cov):
    """The same Odometry through rosbags' generic serializer (the reference for the packed codec)."""
    g = "geometry_msgs/msg/"
    pose = msgs.T(g + "PoseWithCovariance")(
        pose=msgs.T(g + "Pose")(position=msgs.T(g + "Point")(x=x, y=y, z=0.0),
                                orientation=msgs.T(g + "Quaternion")(x=0.0, y=0.0, z=math.sin(theta / 2),
                                                                    w=math.cos(theta / 2))),
        covariance=cov)
    twist = msgs.T(g + "TwistWithCovariance")(
        twist=msgs.T(g + "Twist")(linear=msgs.T(g + "Vector3")(x=v, y=0.0, z=0.0),
                                  angular=msgs.T(g + "Vector3")(x=0.0, y=0.0, z=omega)),
        covariance=cov[::-1].copy())
    return msgs.encode(msgs.T(msgs.ODOMETRY)(header=msgs.header(stamp, frame), child_frame_id=child,
                                             pose=pose, twist=twist), msgs.ODOMETRY)


names = st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=11)
finite = st.floats(-1e6, 1e6, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(st.floats(0, 2e9), names, names, finite, finite, st.floats(-3.14, 3.14), finite, finite)
def test_packed_odometry_is_the_typestore_bytes_both_ways(stamp, frame, child, x, y, theta, v, omega):
    # Names of every length exercise the alignment of the second string and of the floats.
    sample = msgs.OdomSample(stamp, x, y, theta, v, omega, frame, child)
    zero = np.zeros(36)
    assert msgs.encode_odometry(sample) == _typestore_odometry(stamp, frame, child, x, y, theta, v, omega, zero)
    # Covariances a driver fills in are skipped over, not mistaken for the twist.
    theirs = _typestore_odometry(stamp, frame, child, x, y, theta, v, omega, np.arange(36.0) + 0.5)
    o = msgs.decode_odometry(theirs)
    assert (o.x, o.y, o.v, o.omega, o.frame_id, o.child_frame_id) == (x, y, v, omega, frame, child)
    assert o.stamp == pytest.approx(stamp, abs=2e-9) and o.theta == pytest.approx(theta, abs=1e-9)


@pytest.mark.parametrize("frame_len", range(9))
def test_packed_odometry_every_alignment_of_the_strings(frame_len):
    # Lengths 0-8 of both names: every padding before the second string and the floats.
    for child_len in range(9):
        frame, child = "f" * frame_len, "c" * child_len
        payload = msgs.encode_odometry(msgs.OdomSample(12.5, 1.0, -2.0, 0.3, 0.4, -0.1, frame, child))
        assert payload == _typestore_odometry(12.5, frame, child, 1.0, -2.0, 0.3, 0.4, -0.1, np.zeros(36))
        o = msgs.decode_odometry(payload)
        assert (o.frame_id, o.child_frame_id, o.x, o.omega) == (frame, child, 1.0, -0.1)


def test_odometry_string_that_overruns_the_payload_is_rejected():
    good = msgs.encode_odometry(msgs.OdomSample(1.0, 0, 0, 0, 0, 0))
    too_long = good[:12] + struct.pack("<I", 10_000) + good[16:]
    no_nul = good[:16] + b"odomX" + good[21:]
    for bad in (too_long, no_nul):
        with pytest.raises(MessageError, match="string at byte"):
            msgs.decode_odometry(bad)


def test_yaw_from_quaternion_against_rotation_matrix():
    rng = np.random.default_rng(3)
    for q in rng.normal(size=(200, 4)):
        x, y, z, w = q / np.linalg.norm(q)
        # First column of the rotation matrix; yaw = atan2(R10, R00).
        r00 = 1 - 2 * (y * y + z * z)
        r10 = 2 * (x * y + w * z)
        assert msgs.yaw_from_quaternion(x, y, z, w) == pytest.approx(math.atan2(r10, r00), abs=1e-12)


def test_odometry_rejects_non_unit_quaternion_and_nan():
    with pytest.raises(MessageError, match="unit quaternion"):
        msgs.decode_odometry(odom_bytes(0, 0, "odom", "base_link", 0, 0, 0.0, 0.0, 0, 0))
    with pytest.raises(MessageError, match="pose.position.x"):
        msgs.decode_odometry(odom_bytes(0, 0, "odom", "base_link", math.nan, 0, 0.0, 1.0, 0, 0))


# ------------------------------------------------------------------ ScoutStatus

def scout_status_bytes(sec, nsec, lin, ang, state, mode, err, batt) -> bytes:
    c = Cdr().put("i", sec).put("I", nsec).string("base_link")
    c.put("d", lin, ang).put("B", state, mode).put("H", err).put("d", batt)
    for i in range(4):  # ScoutActuatorState
        c.put("B", i).put("h", 0).put("d", 0.0).put("i", 0).put("f", 0.0, 0.0).put("b", 0).put("B", 0)
    c.put("?", False).put("B", 0, 0).put("B", 0, 0)  # light_control_enabled, front/rear light state
    return c.done()


def test_scout_status_layout_matches_hand_built_cdr():
    s = msgs.ScoutStatusSample(stamp=3.5, vehicle_state=1, control_mode=1, error_code=0x0102,
                               battery_voltage=25.2, linear_velocity=0.3, angular_velocity=-0.2)
    assert msgs.encode_scout_status(s) == scout_status_bytes(3, 500_000_000, 0.3, -0.2, 1, 1, 0x0102, 25.2)


def test_scout_status_decode_and_estop_flag():
    for state, estop in ((0, False), (1, True), (2, False)):
        s = msgs.decode_scout_status(scout_status_bytes(1, 0, 0.0, 0.0, state, 1, 0, 24.0))
        assert (s.vehicle_state, s.estop, s.battery_voltage) == (state, estop, 24.0)


def test_scout_msgs_fields_match_agilex_scout_ros2():
    # Field order and types of the generated C structs of agilex scout_ros2 (scout_msgs).
    expected = {
        "ScoutStatus": [("header", "std_msgs/msg/Header"), ("linear_velocity", "float64"),
                        ("angular_velocity", "float64"), ("vehicle_state", "uint8"), ("control_mode", "uint8"),
                        ("error_code", "uint16"), ("battery_voltage", "float64"),
                        ("actuator_states", "scout_msgs/msg/ScoutActuatorState[4]"),
                        ("light_control_enabled", "bool"), ("front_light_state", "scout_msgs/msg/ScoutLightState"),
                        ("rear_light_state", "scout_msgs/msg/ScoutLightState")],
        "ScoutActuatorState": [("motor_id", "uint8"), ("rpm", "int16"), ("current", "float64"),
                               ("pulse_count", "int32"), ("driver_voltage", "float32"),
                               ("driver_temperature", "float32"), ("motor_temperature", "int8"),
                               ("driver_state", "uint8")],
        "ScoutLightState": [("mode", "uint8"), ("custom_value", "uint8")],
        "ScoutLightCmd": [("cmd_ctrl_allowed", "bool"), ("front_mode", "uint8"), ("front_custom_value", "uint8"),
                          ("rear_mode", "uint8"), ("rear_custom_value", "uint8")],
    }
    store = msgs.typestore()
    for name, fields in expected.items():
        _, defs = store.fielddefs[f"scout_msgs/msg/{name}"]
        assert [(n, _typename(d)) for n, d in defs] == fields, name
    consts = store.fielddefs["scout_msgs/msg/ScoutLightCmd"][0]
    assert [(n, v) for n, _, v in consts] == [("LIGHT_CONST_OFF", 0), ("LIGHT_CONST_ON", 1),
                                              ("LIGHT_BREATH", 2), ("LIGHT_CUSTOM", 3)]


def _typename(desc) -> str:
    kind, spec = desc
    if kind.name == "BASE":
        return spec[0]
    if kind.name == "NAME":
        return spec
    inner, n = spec
    return f"{_typename(inner)}[{n}]"


# ------------------------------------------------------------------ zed_msgs

# RIHS01 type hashes in the ZED ROS 2 wrapper's generated code (zed_msgs, rosidl
# *__description.c): the hash covers every field name/type, nested types included.
ZED_RIHS01 = {
    "ObjectsStamped": "0945160ef044aa44b86c8b0e5ae4ed5a8823259eafb37d67e9809efd589d3952",
    "Object": "a15af0066dadda824844d9896ebb9d33c87a0726ca174acdbae4bcec57a1ab03",
    "BoundingBox2Df": "56348cd41a63a681523319519a2d7a0241c396e1ef8fec8241fb17a4c21293d9",
    "BoundingBox2Di": "14d9bb2ef42edfe45329d160bf82909d2db812f20e71e114b408a3647b2c9d70",
    "BoundingBox3D": "e1d7aad1e5f11bc985b8e53d906ee42e831465cf093f5f1d3ed64419a4eb03ed",
    "Keypoint2Df": "f3cde2acac575a10c3841e2d98ba51cd096048d09bf7240f71356a720ecfc037",
    "Keypoint2Di": "9640ce7b2547a1382a21b8cc0cda8600e19b041fca43d8128cbc24e32cc80982",
    "Keypoint3D": "838f35f5ca296ba0be86867a759b9d6449e55ed6ec3eaa7d2f7a261103c23fd1",
    "Skeleton2D": "8231da5f0a74d2690c5095ed5b913e3a5779e32856d5737ed8e3d027c32cb36a",
    "Skeleton3D": "e762798d067f7d681fdee259aa75e28f0fc6eb36dad13e4eddec89c7d8bd6b54",
}


@pytest.mark.parametrize("name", sorted(ZED_RIHS01))
def test_zed_msgs_definitions_hash_like_the_zed_wrapper(name):
    assert msgs.typestore().hash_rihs01(f"zed_msgs/msg/{name}") == "RIHS01_" + ZED_RIHS01[name]


def test_standard_types_hash_like_ros():
    # Published RIHS01 of geometry_msgs/msg/Twist (rosidl, Iron+).
    assert msgs.typestore().hash_rihs01(msgs.TWIST) == \
        "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"


def test_every_custom_msg_file_is_registered():
    names = msgs.custom_types()
    assert set(f"zed_msgs/msg/{n}" for n in ZED_RIHS01) <= set(names)
    assert "scout_msgs/msg/ScoutStatus" in names
    for n in names:
        assert n in msgs.typestore().types


def _objects(n=3):
    rng = np.random.default_rng(7)
    kps = rng.normal(size=(n, 70, 3))
    kps[0, 5:] = np.nan  # the SDK leaves undetected joints NaN
    return msgs_sensors.make_camera_objects(
        12.5, "zed_left_left_camera_frame", rng.normal(size=(n, 3)) * 3, velocity=rng.normal(size=(n, 3)),
        label_id=[4, 9, 17][:n], confidence=[90.0, 55.5, 99.0][:n], tracking_state=[1, 2, 1][:n],
        dimensions=np.tile([0.6, 1.8, 0.4], (n, 1)), keypoints=kps)


def test_objects_stamped_round_trip():
    src = _objects()
    got = msgs_sensors.decode_objects(msgs_sensors.encode_objects(src))
    assert got.stamp == 12.5 and got.frame_id == src.frame_id and len(got) == 3
    np.testing.assert_array_equal(got.label_id, [4, 9, 17])
    np.testing.assert_array_equal(got.tracking_state, [1, 2, 1])
    assert got.label == ("Body_4", "Body_9", "Body_17")
    np.testing.assert_array_equal(got.tracking_ok, [True, False, True])
    assert got.is_person.all()
    # float32 on the wire
    np.testing.assert_array_equal(got.position, src.position.astype(np.float32))
    np.testing.assert_array_equal(got.velocity, src.velocity.astype(np.float32))
    np.testing.assert_array_equal(got.confidence, np.float32([90.0, 55.5, 99.0]))
    np.testing.assert_array_equal(got.keypoints, src.keypoints.astype(np.float32))


def test_objects_stamped_empty_and_layout_prefix():
    payload = msgs_sensors.encode_objects(msgs_sensors.make_camera_objects(2.0, "cam", np.zeros((0, 3))))
    # Header then an empty sequence: the whole message is the header plus a zero count.
    assert payload == Cdr().put("i", 2).put("I", 0).string("cam").put("I", 0).done()
    assert len(msgs_sensors.decode_objects(payload)) == 0


def test_objects_stamped_first_object_layout():
    payload = msgs_sensors.encode_objects(msgs_sensors.make_camera_objects(0.0, "c", [[1.0, 2.0, 3.0]], label_id=[42]))
    # header(8) + "c\0" string(4+2) -> count at 16 (aligned), then Object: label string.
    off = 4 + 16
    assert struct.unpack_from("<I", payload, off)[0] == 1
    assert struct.unpack_from("<I", payload, off + 4)[0] == len("Body_42") + 1
    assert payload[off + 8: off + 16] == b"Body_42\x00"
    assert struct.unpack_from("<h", payload, off + 16)[0] == 42  # int16 label_id, aligned to 2


def test_person_labels_of_detection_and_body_tracking():
    objs = msgs_sensors.make_camera_objects(0.0, "c", np.zeros((3, 3)), label=["Person", "Body_3", "Car"])
    np.testing.assert_array_equal(objs.is_person, [True, True, False])


def test_objects_with_nan_position_rejected():
    bad = msgs_sensors.make_camera_objects(0.0, "c", [[math.nan, 0.0, 0.0]])
    with pytest.raises(MessageError, match="position"):
        msgs_sensors.decode_objects(msgs_sensors.encode_objects(bad))


# Hand-built ObjectsStamped, field by field from robot_link/msg/zed_msgs__*.msg: Object is
# label (string), label_id (int16), sublabel (string), confidence (float32), position
# float32[3], position_covariance float32[6], velocity float32[3], tracking_available
# (bool), tracking_state, action_state (int8), bounding_box_2d (4 Keypoint2Di of
# uint32[2]), bounding_box_3d (8 Keypoint3D of float32[3]), dimensions_3d float32[3],
# skeleton_available (bool), body_format (int8), head_bounding_box_2d (4 Keypoint2Df of
# float32[2]), head_bounding_box_3d (8 Keypoint3D), head_position float32[3], skeleton_2d
# (70 Keypoint2Df), skeleton_3d (70 Keypoint3D). Nested structs add no alignment of
# their own: only their primitives align. The defaults are what encode_objects writes.
def zed_object(c: Cdr, *, label, label_id, confidence, position, velocity, tracking_state, dimensions,
               bbox_3d, keypoints, sublabel="", position_covariance=(0.0,) * 6, tracking_available=True,
               action_state=0, bbox_2d=(0,) * 8, skeleton_available=True, body_format=1,
               head_bbox_2d=(0.0,) * 8, head_bbox_3d=(0.0,) * 24, head_position=(0.0,) * 3,
               skeleton_2d=(0.0,) * 140) -> None:
    c.string(label).put("h", label_id).string(sublabel)
    c.put("f", confidence, *position, *position_covariance, *velocity)
    c.put("?", tracking_available).put("b", tracking_state, action_state)
    c.put("I", *bbox_2d).put("f", *np.ravel(bbox_3d), *dimensions)
    c.put("?", skeleton_available).put("b", body_format)
    c.put("f", *head_bbox_2d, *head_bbox_3d, *head_position, *skeleton_2d, *np.ravel(keypoints))


def objects_stamped_bytes(sec, nsec, frame, objects) -> bytes:
    c = Cdr().put("i", sec).put("I", nsec).string(frame).put("I", len(objects))
    for o in objects:
        zed_object(c, **o)
    return c.done()


ZED_FRAME = "zed_left_left_camera_frame"  # 26 characters: 27 with the NUL, 1 padding byte before the count


def _keypoints(base: float, n_valid: int) -> np.ndarray:
    """(70, 3) skeleton of distinct float32-exact values, NaN from joint ``n_valid`` on."""
    kps = base + 0.125 * np.arange(210.0).reshape(70, 3)
    kps[n_valid:] = np.nan
    return kps


# Object 1 of the emulator-like message: position (1.5, -2.25, 3), dimensions (0.5, 1.75, 0.25);
# its 3D box (encode_objects' corner order, position ± half dimensions) written out.
BOX_1 = [(1.25, -3.125, 3.125), (1.25, -1.375, 3.125), (1.75, -1.375, 3.125), (1.75, -3.125, 3.125),
         (1.25, -3.125, 2.875), (1.25, -1.375, 2.875), (1.75, -1.375, 2.875), (1.75, -3.125, 2.875)]
# Object 2: position (-4, 0.5, -1), dimensions (1, 2, 0.5).
BOX_2 = [(-4.5, -0.5, -0.75), (-4.5, 1.5, -0.75), (-3.5, 1.5, -0.75), (-3.5, -0.5, -0.75),
         (-4.5, -0.5, -1.25), (-4.5, 1.5, -1.25), (-3.5, 1.5, -1.25), (-3.5, -0.5, -1.25)]


def _emulated_objects(label_2="Body_7"):
    """Two objects as the emulator's ZED camera makes them; the second has no skeleton."""
    return msgs_sensors.make_camera_objects(
        12.5, ZED_FRAME, [[1.5, -2.25, 3.0], [-4.0, 0.5, -1.0]], velocity=[[0.5, -0.75, 0.125], [-1.5, 2.0, 0.25]],
        label_id=[291, 7], label=["Body_291", label_2], confidence=[87.5, 42.25], tracking_state=[2, 1],
        dimensions=[[0.5, 1.75, 0.25], [1.0, 2.0, 0.5]],
        keypoints=np.stack([_keypoints(0.5, 40), _keypoints(0.0, 0)]))


def _expected_emulated(label_2="Body_7") -> list[dict]:
    return [
        dict(label="Body_291", label_id=291, confidence=87.5, position=(1.5, -2.25, 3.0),
             velocity=(0.5, -0.75, 0.125), tracking_state=2, dimensions=(0.5, 1.75, 0.25), bbox_3d=BOX_1,
             keypoints=_keypoints(0.5, 40)),
        dict(label=label_2, label_id=7, confidence=42.25, position=(-4.0, 0.5, -1.0),
             velocity=(-1.5, 2.0, 0.25), tracking_state=1, dimensions=(1.0, 2.0, 0.5), bbox_3d=BOX_2,
             keypoints=_keypoints(0.0, 0), skeleton_available=False),
    ]


def test_objects_stamped_one_object_is_the_hand_built_cdr():
    src = _emulated_objects()
    one = msgs_sensors.make_camera_objects(
        src.stamp, src.frame_id, src.position[:1], velocity=src.velocity[:1], label_id=src.label_id[:1],
        label=src.label[:1], confidence=src.confidence[:1], tracking_state=src.tracking_state[:1],
        dimensions=src.dimensions[:1], keypoints=src.keypoints[:1])
    got = msgs_sensors.encode_objects(one)
    assert got == objects_stamped_bytes(12, 500_000_000, ZED_FRAME, _expected_emulated()[:1])
    # The same offsets spelled out (from the start of the payload, after the 4-byte header):
    # frame_id ends at 39, 1 padding byte, count at 40, the object P = 44 on.
    p = 44

    def at(off: int) -> int:  # byte of the object's ``off`` in the whole payload
        return 4 + p + off

    assert struct.unpack_from("<I", got, 4 + 40)[0] == 1
    assert struct.unpack_from("<I", got, at(0))[0] == 9 and got[at(4): at(13)] == b"Body_291\x00"
    assert got[at(13)] == 0 and struct.unpack_from("<h", got, at(14))[0] == 291  # 1 pad, int16 at 2k
    assert struct.unpack_from("<I", got, at(16))[0] == 1 and got[at(20): at(24)] == b"\x00" * 4  # "" + 3 pad
    assert struct.unpack_from("<f", got, at(24))[0] == 87.5
    assert struct.unpack_from("<3f", got, at(28)) == (1.5, -2.25, 3.0)
    assert struct.unpack_from("<6f", got, at(40)) == (0.0,) * 6
    assert struct.unpack_from("<3f", got, at(64)) == (0.5, -0.75, 0.125)
    assert struct.unpack_from("<?bbx", got, at(76)) == (True, 2, 0)  # tracking_available, state, action, 1 pad
    assert struct.unpack_from("<8I", got, at(80)) == (0,) * 8
    assert struct.unpack_from("<3f", got, at(112)) == BOX_1[0] and struct.unpack_from("<3f", got, at(196)) == BOX_1[7]
    assert struct.unpack_from("<3f", got, at(208)) == (0.5, 1.75, 0.25)
    assert struct.unpack_from("<?bxx", got, at(220)) == (True, 1)  # skeleton_available, body_format, 2 pad
    assert struct.unpack_from("<3f", got, at(924)) == (0.5, 0.625, 0.75)  # skeleton_3d joint 0
    assert len(got) == at(1764)  # 70 joints of 12 bytes end the message


@pytest.mark.parametrize("label_2", ["", "B", "Bo", "Bod", "Body_7"])
def test_objects_stamped_two_objects_are_the_hand_built_cdr(label_2):
    # Labels of 1-7 bytes with the NUL: every padding before label_id and sublabel of object 2.
    got = msgs_sensors.encode_objects(_emulated_objects(label_2))
    expected = objects_stamped_bytes(12, 500_000_000, ZED_FRAME, _expected_emulated(label_2))
    assert got == expected
    # Object 2 starts right after object 1 (it ends 4-aligned, on a float32).
    p2 = 4 + 44 + 1764
    n = len(label_2) + 1
    assert struct.unpack_from("<I", got, p2)[0] == n and got[p2 + 4: p2 + 4 + n] == label_2.encode() + b"\x00"
    lid = p2 + 4 + n + n % 2
    assert struct.unpack_from("<h", got, lid)[0] == 7
    conf = lid + 2 + (-(lid + 2 - 4) % 4) + 8  # sublabel "" (4 + 1 bytes, then 3 padding)
    assert struct.unpack_from("<f3f", got, conf) == (42.25, -4.0, 0.5, -1.0)
    assert len(got) == conf + 1764 - 24


def test_objects_stamped_decode_of_hand_built_bytes():
    # Every field distinct and non-zero (also those the decoder skips over), so a field read
    # from the wrong place shows; labels/sublabels of odd lengths put padding everywhere.
    vals = iter(0.25 * np.arange(1, 20000))

    def take(n: int) -> tuple:
        return tuple(float(next(vals)) for _ in range(n))

    objects = []
    for label, sublabel, label_id, state in (("Body_291", "adult", 291, 2), ("Pers", "", -7, 3)):
        objects.append(dict(
            label=label, label_id=label_id, sublabel=sublabel, confidence=take(1)[0], position=take(3),
            position_covariance=take(6), velocity=take(3), tracking_available=True, tracking_state=state,
            action_state=2, bbox_2d=tuple(int(4 * v) for v in take(8)), bbox_3d=np.reshape(take(24), (8, 3)),
            dimensions=take(3), skeleton_available=True, body_format=2, head_bbox_2d=take(8),
            head_bbox_3d=take(24), head_position=take(3), skeleton_2d=take(140),
            keypoints=np.reshape(take(210), (70, 3))))
    objects[1]["keypoints"][65:] = np.nan
    payload = objects_stamped_bytes(1_700_000_000, 250_000_000, ZED_FRAME, objects)
    got = msgs_sensors.decode_objects(payload)
    assert got.stamp == pytest.approx(1_700_000_000.25, abs=1e-6) and got.frame_id == ZED_FRAME
    assert got.label == ("Body_291", "Pers")
    np.testing.assert_array_equal(got.label_id, [291, -7])
    np.testing.assert_array_equal(got.tracking_state, [2, 3])
    np.testing.assert_array_equal(got.tracking_ok, [False, False])
    np.testing.assert_array_equal(got.is_person, [True, False])
    for name, key in (("confidence", "confidence"), ("position", "position"), ("velocity", "velocity"),
                      ("dimensions", "dimensions"), ("keypoints", "keypoints")):
        np.testing.assert_array_equal(getattr(got, name), np.array([o[key] for o in objects], dtype=float),
                                      err_msg=name)
    # Third opinion: rosbags reads every field where it was put, and writes the same bytes.
    msg = msgs.decode(payload, msgs.OBJECTS_STAMPED)
    for o, m in zip(objects, msg.objects):
        assert (m.sublabel, m.tracking_available, m.action_state, m.skeleton_available, m.body_format) == \
            (o["sublabel"], True, 2, True, 2)
        np.testing.assert_array_equal(m.position_covariance, o["position_covariance"])
        np.testing.assert_array_equal([k.kp for k in m.bounding_box_2d.corners], np.reshape(o["bbox_2d"], (4, 2)))
        np.testing.assert_array_equal([k.kp for k in m.bounding_box_3d.corners], o["bbox_3d"])
        np.testing.assert_array_equal([k.kp for k in m.head_bounding_box_2d.corners],
                                      np.reshape(o["head_bbox_2d"], (4, 2)))
        np.testing.assert_array_equal([k.kp for k in m.head_bounding_box_3d.corners],
                                      np.reshape(o["head_bbox_3d"], (8, 3)))
        np.testing.assert_array_equal(m.head_position, o["head_position"])
        np.testing.assert_array_equal([k.kp for k in m.skeleton_2d.keypoints], np.reshape(o["skeleton_2d"], (70, 2)))
    assert msgs.encode(msg, msgs.OBJECTS_STAMPED) == payload


# ------------------------------------------------------------------ PointCloud2

def test_livox_pointcloud_layout():
    pts = np.array([[1.0, 2.0, 3.0], [-4.5, 0.25, 0.0]])
    payload = msgs_sensors.encode_pointcloud(1.0, "livox_frame", pts, intensity=[10, 20], tag=[0, 16], line=[1, 3],
                                     timestamp=[1.5, 2.5])
    msg = msgs.decode(payload, msgs.POINTCLOUD2)
    assert [(f.name, f.offset, f.datatype, f.count) for f in msg.fields] == [
        ("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1), ("intensity", 12, 7, 1),
        ("tag", 16, 2, 1), ("line", 17, 2, 1), ("timestamp", 18, 8, 1)]
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (1, 2, 26, 52)
    expected = struct.pack("<4f2Bd", 1, 2, 3, 10, 0, 1, 1.5) + struct.pack("<4f2Bd", -4.5, 0.25, 0, 20, 16, 3, 2.5)
    assert bytes(msg.data) == expected
    np.testing.assert_array_equal(msgs_sensors.decode_pointcloud(payload).points, pts)


def _cloud(points_bytes: bytes, height, width, step, row_step, fields, bigendian=False) -> bytes:
    pf = msgs.T("sensor_msgs/msg/PointField")
    return msgs.encode_any(
        msgs.POINTCLOUD2, header=msgs.header(0.0, "f"), height=height, width=width,
        fields=[pf(name=n, offset=o, datatype=d, count=1) for n, o, d in fields], is_bigendian=bigendian,
        point_step=step, row_step=row_step, data=np.frombuffer(points_bytes, dtype=np.uint8), is_dense=False)


def test_pointcloud_other_layouts_decode():
    # 2 x 2 organised cloud, float64 xyz in a different order, 4 padding bytes per row, one NaN point.
    rows = []
    pts = [[1, 2, 3], [4, 5, 6], [7, 8, 9], [math.nan, 0, 0]]
    for r in range(2):
        row = b"".join(struct.pack("<ddd", p[2], p[0], p[1]) for p in pts[2 * r: 2 * r + 2])
        rows.append(row + b"\xee" * 4)
    payload = _cloud(b"".join(rows), 2, 2, 24, 52, [("z", 0, 8), ("x", 8, 8), ("y", 16, 8)])
    np.testing.assert_array_equal(msgs_sensors.decode_pointcloud(payload).points, [[1, 2, 3], [4, 5, 6], [7, 8, 9]])
    big = _cloud(struct.pack(">fff", 1.5, -2.0, 0.5), 1, 1, 12, 12, [("x", 0, 7), ("y", 4, 7), ("z", 8, 7)], True)
    np.testing.assert_array_equal(msgs_sensors.decode_pointcloud(big).points, [[1.5, -2.0, 0.5]])


def test_pointcloud_inconsistent_sizes_rejected():
    xyz = [("x", 0, 7), ("y", 4, 7), ("z", 8, 7)]
    with pytest.raises(MessageError, match="data"):
        msgs_sensors.decode_pointcloud(_cloud(b"\x00" * 12, 1, 2, 12, 24, xyz))
    with pytest.raises(MessageError, match="z"):
        msgs_sensors.decode_pointcloud(_cloud(b"\x00" * 12, 1, 1, 12, 12, xyz[:2]))
    with pytest.raises(MessageError, match="offset"):
        msgs_sensors.decode_pointcloud(_cloud(b"\x00" * 12, 1, 1, 12, 12, [("x", 0, 7), ("y", 4, 7), ("z", 10, 7)]))


# livox_ros_driver2's PointXYZRTLT fields (name, offset, datatype, count), written out.
LIVOX_POINTFIELDS = [("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1), ("intensity", 12, 7, 1),
                     ("tag", 16, 2, 1), ("line", 17, 2, 1), ("timestamp", 18, 8, 1)]


def pointcloud_bytes(sec, nsec, frame, height, width, fields, bigendian, point_step, row_step, data,
                     dense) -> bytes:
    """sensor_msgs/PointCloud2: header, height, width (uint32), fields (PointField[]: name,
    offset uint32, datatype uint8, count uint32), is_bigendian, point_step, row_step, data
    (uint8[]), is_dense."""
    c = Cdr().put("i", sec).put("I", nsec).string(frame).put("I", height, width, len(fields))
    for name, offset, datatype, count in fields:
        c.string(name).put("I", offset).put("B", datatype).put("I", count)
    c.put("?", bigendian).put("I", point_step, row_step, len(data)).put("B", *data).put("?", dense)
    return c.done()


# Three points of x, y, z, intensity (float32), tag, line (uint8), timestamp (float64 [ns]),
# packed in 26 bytes each, every value distinct and float32-exact.
CLOUD_POINTS = [(1.5, -2.25, 0.125, 10.0, 16, 1, 1.7e18 + 1024.0),
                (-4.0, 8.5, -0.375, 20.5, 0, 3, 1.7e18 + 2048.0),
                (100.25, 0.75, 2.0, 255.0, 32, 5, 1.7e18 + 4096.0)]


def _encode_livox(frame: str) -> bytes:
    p = np.array(CLOUD_POINTS, dtype=float)
    return msgs_sensors.encode_pointcloud(1_700_000_000.25, frame, p[:, :3], intensity=p[:, 3], tag=p[:, 4],
                                          line=p[:, 5], timestamp=p[:, 6])


@pytest.mark.parametrize("frame", ["", "l", "li", "lid", "livox_frame"])
def test_livox_pointcloud_is_the_hand_built_cdr(frame):
    # frame_id of 1-4 bytes with the NUL: 3, 2, 1 and 0 padding bytes before height ("livox_frame": 0).
    data = b"".join(struct.pack("<4f2Bd", *p) for p in CLOUD_POINTS)
    assert len(data) == 78
    expected = pointcloud_bytes(1_700_000_000, 250_000_000, frame, 1, 3, LIVOX_POINTFIELDS, False, 26, 78, data, True)
    assert _encode_livox(frame) == expected
    cloud = msgs_sensors.decode_pointcloud(expected)
    np.testing.assert_array_equal(cloud.points, [p[:3] for p in CLOUD_POINTS])
    assert cloud.frame_id == frame and cloud.stamp == 1_700_000_000.25
    # Third opinion: rosbags reads the hand-built message field by field.
    msg = msgs.decode(expected, msgs.POINTCLOUD2)
    assert (msg.height, msg.width, msg.is_bigendian, msg.point_step, msg.row_step, msg.is_dense) == \
        (1, 3, False, 26, 78, True)
    assert [(f.name, f.offset, f.datatype, f.count) for f in msg.fields] == LIVOX_POINTFIELDS
    assert bytes(msg.data) == data


def test_livox_pointcloud_bytes_spelled_out():
    # The same message with frame "l", every padding byte written out (no CDR writer).
    def u32(*v: int) -> bytes:
        return struct.pack(f"<{len(v)}I", *v)

    def pad(n: int) -> bytes:
        return b"\x00" * n

    data = b"".join(struct.pack("<4f2Bd", *p) for p in CLOUD_POINTS)
    fields = b"".join([
        u32(2) + b"x\x00" + pad(2) + u32(0) + b"\x07" + pad(3) + u32(1),
        u32(2) + b"y\x00" + pad(2) + u32(4) + b"\x07" + pad(3) + u32(1),
        u32(2) + b"z\x00" + pad(2) + u32(8) + b"\x07" + pad(3) + u32(1),
        u32(10) + b"intensity\x00" + pad(2) + u32(12) + b"\x07" + pad(3) + u32(1),
        u32(4) + b"tag\x00" + u32(16) + b"\x02" + pad(3) + u32(1),
        u32(5) + b"line\x00" + pad(3) + u32(17) + b"\x02" + pad(3) + u32(1),
        u32(10) + b"timestamp\x00" + pad(2) + u32(18) + b"\x08" + pad(3) + u32(1),
    ])
    expected = (HDR + struct.pack("<iI", 1_700_000_000, 250_000_000) + u32(2) + b"l\x00" + pad(2)
                + u32(1, 3, 7) + fields + b"\x00" + pad(3) + u32(26, 78, 78) + data + b"\x01")
    assert len(expected) == 4 + 28 + 160 + 4 + 12 + 78 + 1
    assert _encode_livox("l") == expected
    assert pointcloud_bytes(1_700_000_000, 250_000_000, "l", 1, 3, LIVOX_POINTFIELDS, False, 26, 78, data,
                            True) == expected
    np.testing.assert_array_equal(msgs_sensors.decode_pointcloud(expected).points, [p[:3] for p in CLOUD_POINTS])


def test_hand_built_organised_cloud_decodes():
    # A 2 x 2 cloud of another driver's layout (x, y, z float32 after a uint16 ring; 2 bytes of
    # row padding), big-endian data, not dense: one NaN point is dropped.
    fields = [("ring", 0, 4, 1), ("x", 4, 7, 1), ("y", 8, 7, 1), ("z", 12, 7, 1)]
    pts = [(1.0, 2.0, 3.0), (-1.5, 0.5, 4.25), (math.nan, 1.0, 1.0), (7.0, -8.0, 9.5)]
    rows = [b"".join(struct.pack(">H2x3f", 9, *p) for p in pts[r * 2: r * 2 + 2]) + b"\xee\xee" for r in range(2)]
    payload = pointcloud_bytes(5, 0, "velodyne", 2, 2, fields, True, 16, 34, b"".join(rows), False)
    cloud = msgs_sensors.decode_pointcloud(payload)
    np.testing.assert_array_equal(cloud.points, [pts[0], pts[1], pts[3]])
    assert (cloud.stamp, cloud.frame_id) == (5.0, "velodyne")


# ------------------------------------------------------------------ malformed payloads

DECODERS = {
    "twist": (msgs.decode_twist, msgs.encode_twist(1.0, 0.5)),
    "odom": (msgs.decode_odometry, msgs.encode_odometry(msgs.OdomSample(1.0, 1, 2, 0.5, 0.1, 0.2))),
    "status": (msgs.decode_scout_status, msgs.encode_scout_status(
        msgs.ScoutStatusSample(1.0, 0, 1, 0, 24.0, 0.0, 0.0))),
    "objects": (msgs_sensors.decode_objects, msgs_sensors.encode_objects(_objects(2))),
    "cloud": (msgs_sensors.decode_pointcloud, msgs_sensors.encode_pointcloud(1.0, "l", np.ones((5, 3)))),
}


@pytest.mark.parametrize("name", sorted(DECODERS))
def test_malformed_variants_raise_message_error(name):
    decode, good = DECODERS[name]
    decode(good)  # the valid one passes
    variants = [b"", b"\x00\x01", HDR, b"\x00\x00\x00\x00" + good[4:],  # big-endian header
                good[: len(good) // 2], good[:-5], good + b"\x00" * 16, b"\xff" * len(good)]
    for bad in variants:
        with pytest.raises(MessageError):
            decode(bad)


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(sorted(DECODERS)), st.binary(max_size=600), st.integers(0, 700))
def test_random_corruption_never_raises_anything_but_message_error(name, noise, cut):
    decode, good = DECODERS[name]
    corrupted = HDR + bytes(a ^ b for a, b in zip(good[4:], noise + bytes(len(good))))[:cut]
    with contextlib.suppress(MessageError):
        decode(corrupted)


# ------------------------------------------------------------------ XTypes padding (Cyclone DDS)

def cyclone_wrap(payload: bytes) -> bytes:
    """``payload`` as Cyclone DDS writes it (DDS-XTypes 1.3 7.6.3.1.2): zero bytes appended up
    to a multiple of 4, their count in the last two bits of the options (header byte 3)."""
    assert payload[:4] == HDR
    pad = -len(payload) % 4
    return payload[:3] + bytes([pad]) + payload[4:] + bytes(pad)


def _assert_same(got, expected) -> None:
    if not dataclasses.is_dataclass(expected):
        assert got == expected
        return
    for f in dataclasses.fields(expected):  # arrays (NaN keypoints too) compared element-wise
        np.testing.assert_array_equal(getattr(got, f.name), getattr(expected, f.name), err_msg=f.name)


# Every decoded type, with 0, 1 and 3 padding bytes needed (ScoutStatus is 191 bytes, PointCloud2
# 4k + 26 M + 1); 2 comes from the cloud layouts below.
PADDED = {**DECODERS,
          "cloud_pad3": (msgs_sensors.decode_pointcloud,
                         msgs_sensors.encode_pointcloud(2.0, "livox_frame", np.arange(6.0).reshape(2, 3)))}


def test_padded_cases_need_0_1_and_3_padding_bytes():
    pads = {-len(good) % 4 for _, good in PADDED.values()}
    assert pads == {0, 1, 3}, pads
    assert -len(PADDED["status"][1]) % 4 == 1 and -len(PADDED["cloud_pad3"][1]) % 4 == 3


@pytest.mark.parametrize("name", sorted(PADDED))
def test_cyclone_padded_payload_decodes_to_the_same_values(name):
    decode, good = PADDED[name]
    wrapped = cyclone_wrap(good)
    assert len(wrapped) % 4 == 0 and wrapped[3] == len(wrapped) - len(good)
    _assert_same(decode(wrapped), decode(good))
    # Reserved option bits are not interpreted (as Cyclone DDS does): only the last two count.
    _assert_same(decode(wrapped[:2] + bytes([0x80, 0xFC | wrapped[3]]) + wrapped[4:]), decode(good))


@pytest.mark.parametrize("extra", range(4))
def test_every_padding_count_on_a_cloud(extra):
    # One point of x, y, z float32 plus ``extra`` bytes: the payload needs (-(1 + extra)) % 4 padding.
    raw = struct.pack("<fff", 1.5, -2.0, 0.25) + b"\xee" * extra
    step = 12 + extra
    good = _cloud(raw, 1, 1, step, step, [("x", 0, 7), ("y", 4, 7), ("z", 8, 7)])
    wrapped = cyclone_wrap(good)
    assert wrapped[3] == (-(1 + extra)) % 4
    np.testing.assert_array_equal(msgs_sensors.decode_pointcloud(wrapped).points, [[1.5, -2.0, 0.25]])
    # Padding the header does not announce (rmw_cyclonedds, or RTPS alignment) still passes, up to 3 bytes.
    np.testing.assert_array_equal(msgs_sensors.decode_pointcloud(good + bytes(wrapped[3])).points,
                                  [[1.5, -2.0, 0.25]])


@pytest.mark.parametrize("name", sorted(PADDED))
def test_header_announcing_more_padding_than_there_is_is_rejected(name):
    decode, good = PADDED[name]
    wrapped = cyclone_wrap(good)
    pad = wrapped[3]
    short = [good[:3] + bytes([n]) + good[4:] for n in (1, 2, 3)]  # counted, none appended
    short += [wrapped[:3] + bytes([n]) + wrapped[4:] for n in range(pad + 1, 4)]  # more counted than appended
    if pad:
        short.append(wrapped[:-1])  # one padding byte lost, the count kept
    for bad in short:
        with pytest.raises(MessageError, match="padding bytes its header announces"):
            decode(bad)
    # More padding announced than there are bytes after the header at all.
    for bad in (b"\x00\x01\x00\x01", b"\x00\x01\x00\x03\x00\x00"):
        with pytest.raises(MessageError, match=f"{bad[:4].hex()} announces {bad[3]} padding bytes"):
            decode(bad)


@pytest.mark.parametrize("name", sorted(PADDED))
@pytest.mark.parametrize("kind", ["0000", "0002", "0003", "0006", "0007", "0100"])
def test_big_endian_and_other_encapsulations_are_rejected_by_name(name, kind):
    # 0000 big-endian CDR, 0002/0003 parameter lists, 0006/0007 XCDR2; with and without padding bits.
    decode, good = PADDED[name]
    for options in (b"\x00\x00", b"\x00\x01"):
        header = bytes.fromhex(kind) + options
        with pytest.raises(MessageError, match=f"encapsulation header {header.hex()} is not little-endian CDR"):
            decode(header + good[4:])


def test_stamp_conversion_carries_nanoseconds():
    s = msgs.sec_to_stamp(1.9999999999)
    assert (s.sec, s.nanosec) == (2, 0)
    s = msgs.sec_to_stamp(-0.25)
    assert (s.sec, s.nanosec) == (-1, 750_000_000)
    with pytest.raises(ValueError, match="stamp"):
        msgs.sec_to_stamp(math.nan)


def test_dds_type_name():
    assert msgs.dds_type_name("geometry_msgs/msg/Twist") == "geometry_msgs::msg::dds_::Twist_"


def test_pointcloud_is_dense_only_without_non_finite_points_and_stamps_points_in_ns():
    pts = np.array([[1.0, 2.0, 0.5], [np.nan, 0.0, 0.0]])
    msg = msgs.decode(msgs_sensors.encode_pointcloud(12.25, "livox_frame", pts), msgs.POINTCLOUD2)
    assert msg.is_dense is False
    assert msgs.decode(msgs_sensors.encode_pointcloud(12.25, "f", pts[:1]), msgs.POINTCLOUD2).is_dense is True
    # Livox per-point timestamp: float64 at offset 18 of each 26-byte point, in nanoseconds.
    t = np.frombuffer(bytes(msg.data[:26]), dtype="<f8", count=1, offset=18)[0]
    assert t == 12.25e9
