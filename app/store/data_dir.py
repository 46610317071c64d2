"""The data folder and its database belong together: one study id ties them, checked at open.

A study is two halves: the database (SQLite ``<data>/pedsafe.db`` or ``DATABASE_URL``) and the
files beside it (``trials/*.npz``, ``recordings/*.rrd``, ``series-fallback-*.npz``). Lose or
swap one half and a server would start a fresh study over the other's files and overwrite
``trials/1.npz``. So each study gets a random id, kept in the database (``meta.study_uid``) and
in ``<data>/study-id``; ``Store.open`` refuses, with one line saying why, a fresh database over
a folder that holds files, a database whose study id differs from the folder's, and a database
with recorded trials over a folder that has none of its files. New files carry the id in their
names (``<id>-<trial>.npz``), so two studies' files can never collide even when copied together.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path

MARKER = "study-id"
PATTERNS = ("trials/*.npz", "recordings/*.rrd", "series-fallback-*.npz")


class DataDirMismatch(ValueError):
    """The database and the data folder are not the same study's: no command may open them
    (a ValueError, so the CLI prints the one line and exits with 2)."""


def new_study_uid() -> str:
    """12 hex digits: short enough for file names, 2^48 values so two studies never share one."""
    return secrets.token_hex(6)


def data_files(data_dir: Path) -> list[Path]:
    """A study's files in ``data_dir`` (sorted), whatever their naming."""
    return sorted(p for pattern in PATTERNS for p in Path(data_dir).glob(pattern) if p.is_file())


def read_marker(data_dir: Path) -> str | None:
    path = Path(data_dir) / MARKER
    try:
        return path.read_text().strip() or None
    except FileNotFoundError:
        return None


def write_marker(data_dir: Path, uid: str) -> None:
    """Write ``<data>/study-id`` durably (temp file, fsync, rename), so it is whole or absent."""
    path = Path(data_dir) / MARKER
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w") as fh:
        fh.write(uid + "\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def check(data_dir: Path, database: str, *, fresh: bool, uid: str | None, recorded: int) -> None:
    """Raise ``DataDirMismatch`` unless ``database`` and ``data_dir`` are one study.

    ``fresh``: the database holds no study yet; ``uid``: its study id (None for a database made
    before study ids existed); ``recorded``: how many of its trials have a series file."""
    marked = read_marker(data_dir)
    if fresh:
        files = data_files(data_dir)
        if marked or files:
            what = f"study {marked}" if marked else f"{len(files)} trial file(s) ({files[0].name}, ...)"
            raise DataDirMismatch(
                f"{data_dir} holds {what} but the database {database} has no study: restore that "
                "study's database (or DATABASE_URL), or start the new study in a new --data folder")
        return
    if marked is not None and uid is not None and marked != uid:
        raise DataDirMismatch(f"{data_dir} holds the files of study {marked} but the database {database} "
                              f"is study {uid}: use the matching --data folder and database")
    if marked is None and uid is not None and recorded:
        raise DataDirMismatch(f"the database {database} (study {uid}) has {recorded} recorded trial(s) but "
                              f"{data_dir} has no {MARKER}, so not their files: point --data at the "
                              "study's folder")
