"""Reading what a broken bag still holds: a truncated .mcap or .db3, record by record.

rosbags opens a bag through its index (an MCAP's summary at the end of the file, SQLite's
page structure), so a recording cut short (the recorder killed, a full disk, a copy that
stopped) does not open at all. The messages before the break are still there: an MCAP's
records are read in file order with the ``mcap`` library's stream reader until one is cut,
and a .db3's rows in insertion order with ``sqlite3`` until a page is missing. Both keep
the raw CDR bytes, as the rosbags reader does.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from pathlib import Path


def storage_file(path: Path) -> Path | None:
    """The .mcap or .db3 file of a bag (the file itself, or the one file in its directory)."""
    if path.is_file():
        return path if path.suffix in (".mcap", ".db3") else None
    files = sorted(p for p in path.glob("*") if p.suffix in (".mcap", ".db3"))
    return files[0] if len(files) == 1 else None


def salvage(path: Path) -> tuple[dict[str, str], Iterator[tuple[str, int, bytes]]] | None:
    """``(types by topic, messages (topic, log time [ns], CDR))`` of a damaged bag, or None
    when it is not a single .mcap/.db3. The iterator raises where the file breaks."""
    f = storage_file(path)
    if f is None:
        return None
    return _mcap(f) if f.suffix == ".mcap" else _sqlite(f)


def _mcap(f: Path):
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    fh = open(f, "rb")  # noqa: SIM115 (the generator below closes it when read to the end)
    reader = StreamReader(fh, record_size_limit=1 << 30).records
    schemas: dict[int, str] = {}
    channels: dict[int, str] = {}
    types: dict[str, str] = {}
    head: list[tuple[str, int, bytes]] = []
    # Channels come before their messages: read up to the first message to learn the topics
    # already declared (rosbags declares every connection before writing).
    for rec in reader:
        if isinstance(rec, Schema):
            schemas[rec.id] = rec.name
        elif isinstance(rec, Channel):
            channels[rec.id] = rec.topic
            types[rec.topic] = schemas.get(rec.schema_id, "")
        elif isinstance(rec, Message):
            head.append((channels[rec.channel_id], rec.log_time, bytes(rec.data)))
            break

    def rest() -> Iterator[tuple[str, int, bytes]]:
        try:
            yield from head
            for rec in reader:
                if isinstance(rec, Channel):
                    channels[rec.id] = rec.topic
                elif isinstance(rec, Message) and rec.channel_id in channels:
                    yield channels[rec.channel_id], rec.log_time, bytes(rec.data)
        finally:
            fh.close()

    return types, rest()


def _sqlite(f: Path):
    con = sqlite3.connect(f"file:{f}?mode=ro&immutable=1", uri=True)
    try:
        topics = {row[0]: (row[1], row[2]) for row in con.execute("SELECT id, name, type FROM topics")}
    except sqlite3.DatabaseError:
        con.close()
        raise
    types = {name: typ for name, typ in topics.values()}

    def rest() -> Iterator[tuple[str, int, bytes]]:
        try:
            for topic_id, stamp, data in con.execute("SELECT topic_id, timestamp, data FROM messages"):
                if topic_id in topics:
                    yield topics[topic_id][0], int(stamp), bytes(data)
        finally:
            con.close()

    return types, rest()
