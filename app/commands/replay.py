"""``pedsafe replay TRIAL``: open a trial's rerun recording in the viewer rerun-sdk ships.

The recording is ``<data>/recordings/<study id>-<TRIAL>.rrd`` (where ``pedsafe serve``
writes it; the study id is in ``<data>/study-id``), or TRIAL may be a path to an .rrd file.
The viewer is the ``rerun`` executable installed next to this Python; it is started
detached, so the command returns at once.
"""

from __future__ import annotations

import shlex
import shutil
import subprocess
import sys
from pathlib import Path

from app.store.data_dir import read_marker

RECORDING_DIRS = ("recordings",)


def add_parser(sub) -> None:
    p = sub.add_parser("replay", help="open a trial's rerun recording (.rrd) in the rerun viewer")
    p.add_argument("trial", metavar="TRIAL", help="trial id, or the path of an .rrd file")
    p.add_argument("--data", type=Path, default=Path("data"), metavar="DIR",
                   help="data directory of `pedsafe serve` (default ./data)")
    p.add_argument("--print", dest="print_only", action="store_true",
                   help="print the recording and the viewer command instead of opening it")
    p.set_defaults(run=run)


def find_recording(trial: str, data: Path) -> Path:
    """The .rrd file of ``trial`` (an id or a path); ValueError/FileNotFoundError naming it."""
    text = str(trial).strip()
    if text.endswith(".rrd"):
        path = Path(text)
        if not path.is_file():
            raise FileNotFoundError(f"TRIAL: no recording at {path}")
        return path
    try:
        trial_id = int(text)
    except ValueError:
        raise ValueError(f"TRIAL: expected a trial id or an .rrd file, got {trial!r}") from None
    if trial_id < 0:
        raise ValueError(f"TRIAL: trial ids are >= 0, got {trial_id}")
    # The server names a recording <study id>-<trial>.rrd; a study older than study ids, <trial>.rrd.
    uid = read_marker(Path(data))
    names = ([f"{uid}-{trial_id}.rrd"] if uid else []) + [f"{trial_id}.rrd"]
    candidates = [Path(data) / sub / name for sub in RECORDING_DIRS for name in names]
    for path in candidates:
        if path.is_file():
            return path
    looked = " or ".join(str(p) for p in candidates)
    raise FileNotFoundError(f"TRIAL: no recording of trial {trial_id} ({looked}; "
                            "record trials with `pedsafe serve --rerun`)")


def viewer_executable() -> Path:
    """The ``rerun`` viewer of the installed rerun-sdk (next to this Python, else on PATH)."""
    beside = Path(sys.executable).parent / "rerun"
    if beside.is_file():
        return beside
    found = shutil.which("rerun")
    if found:
        return Path(found)
    raise FileNotFoundError("rerun viewer not found: install rerun-sdk (it provides `rerun`)")


def run(args) -> int:
    path = find_recording(args.trial, args.data)
    command = [str(viewer_executable()), str(path)]
    if args.print_only:
        print(path)
        print(shlex.join(command))
        return 0
    subprocess.Popen(command, start_new_session=True, stdin=subprocess.DEVNULL)
    print(f"opening {path} in the rerun viewer")
    return 0
