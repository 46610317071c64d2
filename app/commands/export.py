"""``pedsafe export TRIAL --mcap``: a stored trial as ROS 2 messages in MCAP, for Foxglove.

Reads the study in ``--data`` (or ``DATABASE_URL``) and writes ``trial-<id>.mcap`` (or
``--out``): odometry, tf, cmd_vel, the pedestrians, the force vectors as markers and the
trial's metadata (app.lab.mcap), as ``GET /api/trials/{id}/trial.mcap`` does.
"""

from __future__ import annotations

import os
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("export", help="write a stored trial as MCAP (ROS 2 messages) for Foxglove",
                       description=__doc__.splitlines()[0])
    p.add_argument("trial", metavar="TRIAL", help="the trial's id (the console's URL shows it)")
    p.add_argument("--mcap", action="store_true", required=True, help="write MCAP (the one format so far)")
    p.add_argument("--data", type=Path, default=Path("data"), metavar="DIR",
                   help="data directory of `pedsafe serve` (default ./data)")
    p.add_argument("--out", type=Path, metavar="FILE", help="output file (default trial-<id>.mcap)")
    p.set_defaults(run=run)


def open_existing_store(data: Path):
    """The study in ``data`` (or DATABASE_URL); ValueError if there is none: a command that
    reads a study must never create an empty one in its place."""
    from app.store.repository import Store

    if not os.environ.get("DATABASE_URL") and not (data / "pedsafe.db").is_file():
        raise ValueError(f"--data: no study database in {data} (pedsafe.db)")
    return Store.open(data)


def run(args) -> int:
    from app.lab.mcap import trial_mcap
    from app.store.repository import NotFound

    try:
        tid = int(args.trial)
    except ValueError:
        raise ValueError(f"TRIAL: expected a trial id, got {args.trial!r}") from None
    store = open_existing_store(args.data)
    try:
        try:
            blinded = bool(store.study()["settings"]["blinded"])
            data = trial_mcap(store, tid, blinded)
        except NotFound as exc:
            raise ValueError(f"TRIAL: {exc}") from None
        if data is None:
            raise ValueError(f"TRIAL: trial {tid} has no recorded time series")
        out = args.out or Path(f"trial-{tid}.mcap")
        out.write_bytes(data)
    finally:
        store.close()
    print(f"wrote {out} ({len(data) / 1e6:.1f} MB)")
    return 0
