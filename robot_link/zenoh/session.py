"""Opening a zenoh session from robot.toml, and rmw_zenoh's per-sample attachment.

Apart from ZenohLink (robot_link/zenoh/link.py) because it is setup, not the link's
running logic, and the emulator and ``pedsafe check`` need the same.
"""

from __future__ import annotations

import json

import zenoh
from zenoh import ext as zext

from robot_link.config import LinkConfig


def zenoh_config(cfg: LinkConfig) -> zenoh.Config:
    """A zenoh.Config from the [zenoh] settings (see ``ZenohSettings``)."""
    z = cfg.zenoh
    try:
        conf = zenoh.Config.from_file(z.config_file) if z.config_file else zenoh.Config()
    except zenoh.ZError as exc:
        raise ValueError(f"zenoh.config_file: {z.config_file}: {exc}") from exc
    # listen is always explicit without a file: a peer would otherwise listen on every interface.
    for key, value in z.resolved().items():
        conf.insert_json5(key, json.dumps(value))
    if json.loads(conf.get_json("scouting/multicast/enabled")) is None:
        conf.insert_json5("scouting/multicast/enabled", "false")  # off unless asked for
    return conf


def open_session(cfg: LinkConfig) -> zenoh.Session:
    try:
        return zenoh.open(zenoh_config(cfg))
    except zenoh.ZError as exc:
        z = cfg.zenoh
        r = z.resolved()
        raise ConnectionError(f"zenoh: cannot open a {r.get('mode', 'configured')} session (connect "
                              f"{r.get('connect/endpoints', 'from ' + z.config_file)}, listen "
                              f"{r.get('listen/endpoints', 'from ' + z.config_file)}): {exc}") from exc


def rmw_attachment(sequence_number: int, source_timestamp_ns: int, gid: bytes) -> bytes:
    """rmw_zenoh's per-sample attachment: int64 seq, int64 timestamp [ns], 16-byte GID.

    Serialized with zenoh-ext like rmw_zenoh_cpp (std::array -> LEB128 length + bytes):
    8 + 8 + 1 + 16 = 33 bytes.
    """
    if len(gid) != 16:
        raise ValueError(f"gid: expected 16 bytes, got {len(gid)}")
    return zext.z_serialize((zext.Int64(sequence_number), zext.Int64(source_timestamp_ns), bytes(gid))).to_bytes()


