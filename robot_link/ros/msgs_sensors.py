"""The sensor messages as arrays: ZED body tracking (ObjectsStamped) and Livox PointCloud2.

``CameraObjects`` is one zed_msgs/ObjectsStamped (persons tracked by one ZED camera,
in its camera frame) and ``Cloud`` the x, y, z of one sensor_msgs/PointCloud2; each
comes with its encoder and its validating decoder (:class:`robot_link.ros.msgs.MessageError`
on anything malformed or non-finite). Encoding writes what the real drivers publish
(the ZED wrapper's body tracker, livox_ros_driver2's PointXYZRTLT layout); decoding
reads any PointCloud2 layout. The typestore and CDR codec are ``robot_link.ros.msgs``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robot_link.ros.msgs import OBJECTS_STAMPED, POINTCLOUD2, MessageError, T, decode, encode, header, stamp_to_sec

# ZED tracking_state values (zed_msgs/Object).
TRACKING_OFF, TRACKING_OK, TRACKING_SEARCHING, TRACKING_TERMINATE = 0, 1, 2, 3

# sensor_msgs/PointField datatype -> numpy scalar type.
_POINTFIELD_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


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
    """A Livox-layout PointCloud2 (height 1, width M) of (M, 3) ``points`` [m]; ``timestamp``
    per point [ns] as the Livox driver's (default: ``stamp``'s)."""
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
    rec["timestamp"] = stamp * 1e9 if timestamp is None else timestamp
    field = T("sensor_msgs/msg/PointField")
    fields = [field(name=n, offset=o, datatype=d, count=1) for n, o, d in LIVOX_FIELDS]
    msg = T(POINTCLOUD2)(
        header=header(stamp, frame_id), height=1, width=m, fields=fields, is_bigendian=False,
        point_step=LIVOX_POINT_STEP, row_step=LIVOX_POINT_STEP * m,
        data=np.frombuffer(rec.tobytes(), dtype=np.uint8), is_dense=bool(np.isfinite(pts).all()),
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
