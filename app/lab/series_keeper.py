"""Where a trial's 50 Hz series goes when it ends, also when the disk fails.

The series recorder hands a trial's ticks over once (``SeriesRecorder.take``); from then on the
arrays exist only here, so a write error must neither lose them nor keep the trial from ending.
``save`` writes ``trials/<stem>.npz``, else ``series-fallback-<stem>.npz`` beside the database,
else keeps the arrays in ``unsaved``; ``resaved`` writes a kept series once space is back
(a storage retry calls it, app/lab/commits.py); ``write_aside_unsaved`` is the last try at
shutdown, naming in the log every series that no disk took.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from app.lab.commits import describe
from app.store.repository import Store
from app.store.series import SeriesRecorder, save_series

log = logging.getLogger("pedsafe.lab")

# A trial's series as written: (path relative to the data dir, the arrays, what went wrong).
Saved = tuple[str | None, dict[str, Any] | None, str | None]


def compute_metrics(series: dict[str, Any]) -> dict[str, Any]:
    """Objective metrics (nav_core.metrics) of a recorded series."""
    from nav_core.metrics import trial_metrics

    m = trial_metrics(series["t"], series["robot_xy"], series["robot_theta"], series["robot_v"],
                      series["ped_xy"], series["ped_vel"], start=series["start"], goal=series["goal"],
                      walls=series["walls"])  # none seen: an empty (0, 2, 2), as trial_metrics takes it
    out = {}
    for k, v in m.as_dict().items():
        out[k] = bool(v) if isinstance(v, (bool, np.bool_)) else (None if v is None else float(v))
    return out


class SeriesKeeper:
    """The series files of one study's trials (``store.file_stem`` names them)."""

    def __init__(self, store: Store, recorder: SeriesRecorder) -> None:
        self.store = store
        self.recorder = recorder
        # Series that could not be written anywhere (disk full): kept here, never dropped.
        self.unsaved: dict[int, dict[str, Any]] = {}

    def save(self, tid: int) -> Saved:
        """Write the trial's series: (path relative to the data dir, arrays, what went wrong).

        A write error is retried once at ``<data dir>/series-fallback-<stem>.npz``, and if
        that fails too the arrays stay in ``unsaved``."""
        series = self.recorder.take(tid)
        if series is None:
            return None, None, None
        data_dir = self.store.data_dir
        stem = self.store.file_stem(tid)
        target = self.store.series_dir / f"{stem}.npz"
        try:
            return str(save_series(target, series).relative_to(data_dir)), series, None
        except Exception as exc:
            error = f"series not written to {target.relative_to(data_dir)} ({type(exc).__name__}: {exc})"
            log.exception("trial %s: %s", tid, error)
        fallback = data_dir / f"series-fallback-{stem}.npz"
        try:
            path = str(save_series(fallback, series).relative_to(data_dir))
            return path, series, f"{error}; saved to {path} instead"
        except Exception as exc:
            log.exception("trial %s: fallback series file failed too; kept in memory", tid)
            self.unsaved[tid] = series
            return None, series, (f"{error}; fallback {fallback.name} failed too ({type(exc).__name__}: "
                                  f"{exc}); kept in memory only")

    def resaved(self, tid: int, saved: Saved) -> Saved:
        """``saved`` again, with the series written now if it was kept in memory (disk full then)."""
        path, series, error = saved
        if path is not None or tid not in self.unsaved:
            return saved
        target = self.store.series_dir / f"{self.store.file_stem(tid)}.npz"
        try:
            path = str(save_series(target, self.unsaved[tid]).relative_to(self.store.data_dir))
        except OSError:
            return saved
        del self.unsaved[tid]
        log.warning("trial %s: series written to %s once storage recovered", tid, path)
        return path, series, f"{error}; written to {path} once storage recovered"

    def write_aside_unsaved(self) -> None:
        """At shutdown, a series kept in memory gets one more try beside the database, else is
        named lost in the log, never dropped silently."""
        for tid in list(self.unsaved):
            target = self.store.data_dir / f"series-fallback-{self.store.file_stem(tid)}.npz"
            try:
                save_series(target, self.unsaved.pop(tid))
                log.warning("trial %s: series kept in memory written to %s at shutdown", tid, target)
            except Exception as exc:  # the last try: whatever it was, name the loss and go on
                log.error("trial %s: series LOST at shutdown: no room for %s (%s)", tid, target,
                          describe(exc))
