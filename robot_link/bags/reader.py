"""Opening a rosbag2 recording and reading its messages by the role each topic plays.

rosbags reads both storage formats (a bag directory with ``metadata.yaml`` and ``.db3`` or
``.mcap`` files, or a bare ``.mcap``/``.db3`` file) and gives every message's log time and
its raw CDR bytes; pedsafe decodes those with its own codecs (robot_link.ros), so a bag is
parsed exactly as the robot's live messages are. Which topic is which comes from robot.toml
(``[topics]``, ``[[cameras]]``), so a bag recorded under other names needs only a config.

Everything that can go wrong with a file is a :class:`BagError` with one line naming the
file and the problem; a bag that breaks part-way (a truncated recording) is read up to where
it breaks, and ``BagMessages.truncated`` says where and why.
"""

from __future__ import annotations

import contextlib
import hashlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path

from robot_link.config import LinkConfig
from robot_link.ros import msgs


class BagError(ValueError):
    """A bag that cannot be scored as asked: the message names the file and the problem."""


class Role(StrEnum):
    """What a topic carries for scoring."""

    ODOM = "odom"
    CMD_VEL = "cmd_vel"
    CAMERA = "camera"
    LIDAR = "lidar"
    STATUS = "scout_status"
    MARKERS = "markers"
    TRACKS = "tracks"


# The message type each role must have (a camera or tracks topic: the ZED wrapper's objects).
ROLE_TYPES = {
    Role.ODOM: msgs.ODOMETRY, Role.CMD_VEL: msgs.TWIST, Role.CAMERA: msgs.OBJECTS_STAMPED,
    Role.LIDAR: msgs.POINTCLOUD2, Role.STATUS: msgs.SCOUT_STATUS, Role.MARKERS: "std_msgs/msg/String",
    Role.TRACKS: msgs.OBJECTS_STAMPED,
}


@dataclass(frozen=True)
class Topic:
    """One topic a bag is read for: its ``role``, ROS ``name``, and ``source`` (the camera's
    name for a camera, the role's name otherwise)."""

    role: Role
    name: str
    source: str


@dataclass(frozen=True)
class Message:
    """One recorded message: ``t`` its log time [s] since the bag's first message (kept
    relative: seconds since 1970 as a float resolve only ~0.2 µs), ``payload`` CDR bytes."""

    t: float
    topic: Topic
    payload: bytes


@dataclass
class BagMessages:
    """A bag's messages of the topics asked for, in log-time order, and what reading found:
    ``counts`` messages per topic name, ``truncated`` why reading stopped early ("" if it did
    not), ``sha256`` of the bag's files, ``missing`` optional topics the bag does not have."""

    path: Path
    messages: list[Message]
    start_ns: int  # log time of the first message [ns since the epoch]
    counts: dict[str, int]
    sha256: str
    truncated: str = ""
    missing: tuple[str, ...] = ()
    types: dict[str, str] = field(default_factory=dict)


def wanted_topics(cfg: LinkConfig, *, markers: str | None = None, tracks: str | None = None,
                  lidar: bool = True) -> list[Topic]:
    """The topics to read, from robot.toml's names: odometry and cmd_vel always; the
    cameras and the lidar unless a recorded ``tracks`` topic replaces perception."""
    out = [Topic(Role.ODOM, cfg.topics.odom, Role.ODOM), Topic(Role.CMD_VEL, cfg.topics.cmd_vel, Role.CMD_VEL),
           Topic(Role.STATUS, cfg.topics.scout_status, Role.STATUS)]
    if tracks:
        out.append(Topic(Role.TRACKS, tracks, Role.TRACKS))
    else:
        out += [Topic(Role.CAMERA, cfg.camera_topic(c), c.name) for c in cfg.cameras]
    if lidar:
        out.append(Topic(Role.LIDAR, cfg.topics.lidar, "lidar"))
    if markers:
        out.append(Topic(Role.MARKERS, markers, Role.MARKERS))
    return out


# Roles a bag may lack: the base's status, and the lidar (then no walls: wall clearance is
# not scored); the others are needed for the metrics.
OPTIONAL = {Role.STATUS, Role.LIDAR}


def file_hash(path: Path) -> str:
    """SHA-256 over the bag's files (a directory: every file, in name order, with its name)."""
    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for p in files:
        if path.is_dir():
            h.update(p.relative_to(path).as_posix().encode() + b"\0")
        with open(p, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


def _open(path: Path):
    from rosbags.rosbag2 import Reader

    if not path.exists():
        raise BagError(f"{path}: no such file or directory")
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # rosbags raises its own errors, and OSError/KeyError on foreign files
        raise BagError(f"{path}: not a rosbag2 recording ({_one_line(exc)})") from None
    return reader


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return (text[0] if text else type(exc).__name__)[:200]


def _check_topics(path: Path, topics: list[Topic], present: dict[str, str]) -> dict[str, Topic]:
    by_name = {t.name: t for t in topics if t.name in present}
    for name, topic in by_name.items():
        want = ROLE_TYPES[topic.role]
        if present[name] != want:
            raise BagError(f"{path}: topic {name} has type {present[name] or 'unknown'}, expected {want}")
    needed = [t for t in topics if t.name not in present and t.role not in OPTIONAL]
    if needed:
        names = ", ".join(t.name for t in needed)
        raise BagError(f"{path}: missing topic {names} (the bag has {', '.join(sorted(present)) or 'none'}; "
                       f"set the names in robot.toml's [topics]/[[cameras]])")
    return by_name


def _rosbags(reader, names: set[str]) -> tuple[dict[str, str], Iterator[tuple[str, int, bytes]]]:
    present = {c.topic: c.msgtype for c in reader.connections}

    def it() -> Iterator[tuple[str, int, bytes]]:
        # Only the topics asked for: a bag's camera images would otherwise be read too.
        for conn, stamp_ns, data in reader.messages(connections=[c for c in reader.connections if c.topic in names]):
            yield conn.topic, stamp_ns, data

    return present, it()


def read_bag(path: str | Path, topics: list[Topic]) -> BagMessages:
    """Every message of ``topics`` in ``path``, by log time. BagError if the file is not a
    bag, a needed topic is missing, or a topic has another type than its role needs. A bag
    that rosbags cannot open because it was cut short is salvaged (robot_link.bags.salvage)
    and read up to the break; ``truncated`` then says so, as it does for a break part-way."""
    from robot_link.bags.salvage import salvage

    path = Path(path)
    reader, opened = None, ""
    try:
        reader = _open(path)
        present, it = _rosbags(reader, {t.name for t in topics})
    except BagError as exc:
        try:
            found = salvage(path) if path.exists() else None
        except Exception:  # not even the table of topics: the file is no bag at all
            found = None
        if found is None:
            raise
        present, it = found
        opened = str(exc).partition(" (")[2].rstrip(")") or str(exc)
    raw: list[tuple[int, Topic, bytes]] = []
    truncated, broke = "", ""
    try:
        by_name = _check_topics(path, topics, present)
        counts = {name: 0 for name in by_name}
        while True:
            try:
                name, stamp_ns, data = next(it)
            except StopIteration:
                break
            except Exception as exc:  # a truncated or corrupt file: keep what came before
                broke = _one_line(exc)
                break
            topic = by_name.get(name)
            if topic is None:
                continue
            counts[name] += 1
            raw.append((int(stamp_ns), topic, bytes(data)))
    finally:
        if reader is not None:
            with contextlib.suppress(Exception):  # closing a broken file must not hide what was read
                reader.close()
    if (opened or broke) and not raw:
        raise BagError(f"{path}: not a readable rosbag2 recording ({broke or opened})")
    if broke:
        truncated = f"bag breaks after {(raw[-1][0] - min(r[0] for r in raw)) * 1e-9:.2f} s ({broke})"
    elif opened:
        truncated = (f"bag damaged ({opened}); read {len(raw)} messages, "
                     f"{(raw[-1][0] - min(r[0] for r in raw)) * 1e-9:.2f} s")
    missing = [t for t in topics if t.name not in present]
    raw.sort(key=lambda m: m[0])  # stable: ties keep the bag's order
    start_ns = raw[0][0] if raw else 0
    messages = [Message((ns - start_ns) * 1e-9, topic, data) for ns, topic, data in raw]
    return BagMessages(path, messages, start_ns, counts, file_hash(path), truncated,
                       tuple(t.name for t in missing), {n: present[n] for n in by_name})
