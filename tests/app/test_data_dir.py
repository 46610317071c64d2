"""A study's database and its data folder cannot be silently replaced (issue 20, items 4 and 8).

Each case first makes the fault as a lab would meet it (the database deleted, a fresh
``DATABASE_URL`` over an old ``--data``, a folder without its files, a corrupted file), then
checks that nothing opens it, that ``pedsafe serve`` says why in one line with exit 2, and
that the old files are byte for byte what they were.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from app.store.data_dir import DataDirMismatch, data_files
from app.store.repository import Store, StoreUnreadable
from tests.app.apptest_support import serve

ROOT = Path(__file__).resolve().parents[2]


def pedsafe_serve(data: Path, **env: str) -> subprocess.CompletedProcess:
    """``pedsafe serve`` on ``data`` (port 0); a refused start exits at once."""
    return subprocess.run([sys.executable, "-m", "app.cli", "serve", "--data", str(data), "--port", "0",
                           "--no-view", "--no-rerun"], check=False, cwd=ROOT, capture_output=True, text=True,
                          timeout=300,
                          env=dict(os.environ, PEDSAFE_PASSWORD="data-dir-password", PYTHONPATH=str(ROOT), **env))


def one_line_exit_2(proc: subprocess.CompletedProcess, *needles: str) -> None:
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    err = proc.stderr.strip()
    assert "\n" not in err and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, err


def snapshot(data: Path) -> dict[str, bytes]:
    return {str(p.relative_to(data)): p.read_bytes() for p in data_files(data)}


@pytest.fixture(scope="module")
def old_study(tmp_path_factory):
    """A data folder with one trial really run (its series and its rerun recording)."""
    tmp = tmp_path_factory.mktemp("old")
    with serve(tmp, rerun=True) as s:
        tid = s.register()["schedule"][0]["trial_id"]
        s.run(tid)
        uid = s.lab.store.study_uid
    data = tmp / "data"
    assert (data / "trials" / f"{uid}-{tid}.npz").is_file()
    assert (data / "recordings" / f"{uid}-{tid}.rrd").is_file()
    return data, uid, tid


def copy_of(old_study, tmp_path) -> Path:
    data = tmp_path / "data"
    shutil.copytree(old_study[0], data)
    return data


def test_a_folder_whose_database_was_deleted_refuses_to_start_and_keeps_its_files(old_study, tmp_path):
    data = copy_of(old_study, tmp_path)
    for name in ("pedsafe.db", "pedsafe.db-wal", "pedsafe.db-shm"):
        (data / name).unlink(missing_ok=True)
    before = snapshot(data)
    with pytest.raises(DataDirMismatch, match="has no study"):
        Store.open(data)
    one_line_exit_2(pedsafe_serve(data), "has no study", f"study {old_study[1]}", "new --data")
    assert snapshot(data) == before  # not one file replaced
    with pytest.raises(DataDirMismatch):  # the refused start left nothing that would pass next time
        Store.open(data)


def test_a_fresh_database_url_over_an_old_data_folder_is_refused(old_study, tmp_path):
    data = copy_of(old_study, tmp_path)
    before = snapshot(data)
    other = f"sqlite:///{tmp_path / 'elsewhere.db'}"
    with pytest.raises(DataDirMismatch, match="has no study"):
        Store.open(data, other)
    one_line_exit_2(pedsafe_serve(data, DATABASE_URL=other), "has no study")
    assert snapshot(data) == before


def test_a_folder_holding_only_trial_files_is_refused_too(old_study, tmp_path):
    data = copy_of(old_study, tmp_path)
    (data / "study-id").unlink()
    for name in ("pedsafe.db", "pedsafe.db-wal", "pedsafe.db-shm"):
        (data / name).unlink(missing_ok=True)
    with pytest.raises(DataDirMismatch, match=r"2 trial file\(s\)"):
        Store.open(data)


def test_a_database_with_recorded_trials_over_a_folder_without_them_is_refused(old_study, tmp_path):
    data = copy_of(old_study, tmp_path)
    empty = tmp_path / "new"
    with pytest.raises(DataDirMismatch, match="1 recorded trial"):
        Store.open(empty, f"sqlite:///{data / 'pedsafe.db'}")
    assert not (empty / "study-id").exists()


def test_a_database_and_a_folder_of_two_different_studies_are_refused(old_study, tmp_path):
    data = copy_of(old_study, tmp_path)
    Store.open(tmp_path / "other").close()
    shutil.copy(tmp_path / "other" / "study-id", data / "study-id")
    other_uid = (data / "study-id").read_text().strip()
    assert other_uid != old_study[1]
    with pytest.raises(DataDirMismatch, match=f"files of study {other_uid}.*is study {old_study[1]}"):
        Store.open(data)


def test_the_matching_database_and_folder_open_as_before(old_study, tmp_path):
    data = copy_of(old_study, tmp_path)
    s = Store.open(data)
    try:
        assert s.study_uid == old_study[1]
        assert s.trial(old_study[2]).series_path == f"trials/{old_study[1]}-{old_study[2]}.npz"
    finally:
        s.close()


def test_two_studies_never_name_a_file_alike(tmp_path):
    a, b = Store.open(tmp_path / "a"), Store.open(tmp_path / "b")
    try:
        assert a.study_uid != b.study_uid
        assert a.file_stem(1) != b.file_stem(1)
        assert a.file_stem(1) == f"{a.study_uid}-1"
    finally:
        a.close()
        b.close()


def test_a_study_older_than_study_ids_keeps_its_plain_file_names(tmp_path):
    data = tmp_path / "data"
    Store.open(data).close()
    con = sqlite3.connect(data / "pedsafe.db")  # as a database made before study ids was
    con.execute("delete from meta where key in ('study_uid', 'file_prefix')")
    con.commit()
    con.close()
    (data / "study-id").unlink()
    s = Store.open(data)
    try:
        assert s.file_stem(7) == "7" and (data / "study-id").read_text().strip() == s.study_uid
    finally:
        s.close()


def test_a_corrupted_database_gives_one_line_and_exit_2(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    (data / "pedsafe.db").write_bytes(b"this is not a database file" * 200)
    with pytest.raises(StoreUnreadable, match="file is not a database"):
        Store.open(data)
    one_line_exit_2(pedsafe_serve(data), "cannot be opened", "file is not a database")
