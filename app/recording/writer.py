"""One rerun recording (``<trial_id>.rrd``, or the server's ``<study id>-<trial_id>.rrd``) per trial,
written off the control thread.

``TrialRecorder`` is a ``TickSink``: ``on_tick`` only appends the record to a queue;
the recorder's own thread turns ticks into columns and sends them with
``send_columns`` every ``batch_s`` seconds. A recording is finalized (flushed, file
closed with its footer) when the trial ends — finished or aborted — and when the
recorder stops, so an interrupted trial still leaves a readable file.

Recording layout (timeline ``trial_time``, a duration in seconds since trial start;
world frame ``odom``, x forward, y left, z up, metres):

    world/walls                 LineStrips3D   whenever the link's walls change
    world/goal                  Points3D       whenever the goal changes
    world/robot                 Transform3D    pose per tick (translation, yaw quaternion)
    world/robot/body, /heading  Boxes3D, Arrows3D   static, in the robot frame
    world/path                  LineStrips3D   path so far, once per batch
    world/peds                  Points3D       tracked pedestrians per tick (+ ``ped_id``)
    world/peds/velocity         Arrows3D       velocity [m/s] drawn as metres per second
    world/peds/prediction       LineStrips3D   constant-velocity prediction over T_h
    world/forces/<kind>         Arrows3D       kind in desired|social|boundary|total; arrow
                                               length log-scaled (``ARROW_SCALE``), raw
                                               force [N] in components ``fx``, ``fy``
    scalars/<name>              Scalars        pttc (min over pedestrians, NaN if none
                                               approaching), speed, omega, distance,
                                               v_cmd, omega_cmd, s, force (|F|)
    trial/info, trial/outcome   TextDocument   static metadata and end state
    properties ``trial``, ``params``, ``outcome``   (the variant only if it was disclosed)

``app.recording.reader`` reads such a file back.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from app.common.palette import FORCE_COLORS
from app.control.ticks import TickRecord, TrialInfo
from app.view.scene import PED_RADIUS, ROBOT_SIZE, Frame, frame_from_tick, prediction_horizon
from nav_core.field import display_vectors

log = logging.getLogger("pedsafe.recorder")

APP_ID = "pedsafe"
TIMELINE = "trial_time"
SCALARS = ("pttc", "speed", "omega", "distance", "v_cmd", "omega_cmd", "s", "force")
FORCE_KINDS = ("desired", "social", "boundary", "total")
# Recorded force arrows: log scale, 1 m at 10⁴ N (see nav_core.field.display_vectors).
ARROW_SCALE: dict[str, Any] = dict(max_len=1.0, mode="log", ref=1.0, saturation=1e4)


def _ran(forces: np.ndarray | None) -> np.ndarray:
    """A force of a frame whose navigator ran (all of them are set then)."""
    assert forces is not None
    return forces


@dataclass
class _Open:
    """State of the recording being written (recorder thread only)."""

    info: TrialInfo
    stream: rr.RecordingStream
    path: Path
    t_h: float
    frames: list[Frame]
    path_xy: list[tuple[float, float]]
    params_sent: bool = False
    walls: np.ndarray | None = None
    goal: np.ndarray | None = None
    ticks: int = 0
    t_last: float = 0.0
    last_flush: float = 0.0


class TrialRecorder:
    """Writes ``<out_dir>/<stem(trial_id)>.rrd`` for every trial; a ``TickSink``.

    ``batch_s`` [s] wall time between ``send_columns`` batches; ``max_pending`` ticks
    may wait in the queue before new ones are dropped (counted in ``dropped``).
    """

    def __init__(self, out_dir: str | Path, *, app_id: str = APP_ID, batch_s: float = 0.5,
                 max_pending: int = 30_000, path_every: int = 5,
                 stem: Callable[[int], str] = str) -> None:
        if not batch_s > 0:
            raise ValueError(f"batch_s: must be > 0, got {batch_s!r}")
        self.out_dir = Path(out_dir)
        # The file name of a trial (the server's: ``Store.file_stem``, with the study id).
        self.stem = stem
        self.app_id = app_id
        self.batch_s = float(batch_s)
        self.max_pending = int(max_pending)
        self.path_every = max(1, int(path_every))
        self.dropped = 0
        self.written: dict[int, Path] = {}  # finalized recordings
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._pending = 0
        self._active: int | None = None
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    # ---- lifecycle -------------------------------------------------------------
    def start(self) -> TrialRecorder:
        with self._lock:
            if self._thread is None or not self._thread.is_alive():
                self.out_dir.mkdir(parents=True, exist_ok=True)
                self._thread = threading.Thread(target=self._run, name="pedsafe-recorder",
                                                daemon=True)
                self._thread.start()
        return self

    def stop(self, timeout: float = 10.0) -> None:
        """Finalize any open recording (as aborted) and end the thread."""
        thread = self._thread
        if thread is None:
            return
        self._queue.put(("stop",))
        thread.join(timeout)
        self._thread = None

    def path_for(self, trial_id: int) -> Path:
        return self.out_dir / f"{self.stem(int(trial_id))}.rrd"

    # ---- TickSink (called on the control thread: O(1), never blocks) -------------
    def on_trial_start(self, info: TrialInfo) -> None:
        if self._thread is None:
            self.start()
        self._active = info.trial_id
        self._queue.put(("start", info))

    def on_tick(self, record: TickRecord) -> None:
        active = self._active
        if active is None or (record.trial_id is not None and record.trial_id != active):
            return
        if self._pending >= self.max_pending:
            self.dropped += 1
            return
        self._pending += 1
        self._queue.put(("tick", record))

    def on_trial_end(self, info: TrialInfo, state: str, reason: str | None) -> None:
        self._active = None
        self._queue.put(("end", info, state, reason))

    # ---- recorder thread ---------------------------------------------------------
    def _run(self) -> None:
        current: _Open | None = None
        while True:
            timeout = self.batch_s if current is not None else None
            try:
                item = self._queue.get(timeout=timeout)
            except queue.Empty:
                item = None
            try:
                if item is None:
                    pass
                elif item[0] == "tick":
                    self._pending -= 1
                    if current is not None:
                        current.frames.append(frame_from_tick(item[1]))
                elif item[0] == "start":
                    if current is not None:
                        self._finalize(current, "aborted", "a new trial started before it ended")
                    current = self._open(item[1])
                elif item[0] == "end":
                    if current is not None and current.info.trial_id == item[1].trial_id:
                        self._finalize(current, item[2], item[3], end_info=item[1])
                        current = None
                elif item[0] == "stop":
                    if current is not None:
                        self._finalize(current, "aborted", "recorder stopped (server shutdown)")
                    return
                if current is not None and time.monotonic() - current.last_flush >= self.batch_s:
                    self._flush(current)
            except Exception:  # a broken recording must not kill the recorder thread
                log.exception("recorder: failed handling %s", item[0] if item else "timer")
                if current is not None and item is not None and item[0] in ("end", "stop"):
                    current = None
                if item is not None and item[0] == "stop":
                    return

    def _open(self, info: TrialInfo) -> _Open:
        path = self.path_for(info.trial_id)
        stream = rr.RecordingStream(self.app_id, recording_id=str(info.trial_id))
        stream.save(path)
        stream.send_recording_name(f"trial {info.trial_id} · {info.participant_code} · "
                                   f"{info.variant_code}")
        trial_props: dict[str, Any] = dict(trial_id=info.trial_id,
                                           participant_code=info.participant_code,
                                           variant_code=info.variant_code,
                                           simulated=info.simulated)
        if info.variant is not None:
            trial_props["variant"] = str(info.variant)
        stream.send_property("trial", rr.AnyValues(**trial_props))
        # Like the trial's series file: while blinded, the parameters would tell the
        # variant (T_h is 0 only for SFM/TSFM), so they wait until it is disclosed.
        params = _plain(info.params) if info.variant is not None else {}
        if params:
            stream.send_property("params", rr.AnyValues(**params))
        lines = [f"# {info.title}", "",
                 f"- participant: `{info.participant_code}`",
                 f"- variant code: `{info.variant_code}`"]
        if info.variant is not None:
            lines.append(f"- variant: `{info.variant}`")
        lines.append(f"- simulated: {info.simulated}")
        if params:
            lines += ["", "| parameter | value |", "|---|---|"]
            lines += [f"| {k} | {v} |" for k, v in params.items()]
        stream.log("trial/info", rr.TextDocument("\n".join(lines), media_type="text/markdown"),
                   static=True)
        half = np.array(ROBOT_SIZE) / 2
        stream.log("world/robot/body", rr.Boxes3D(half_sizes=[half], centers=[[0, 0, half[2]]],
                                                  colors=[(90, 90, 90)]), static=True)
        stream.log("world/robot/heading", rr.Arrows3D(origins=[[0, 0, 2 * half[2]]],
                                                      vectors=[[0.6, 0, 0]],
                                                      colors=[(250, 200, 0)]), static=True)
        log.info("recording trial %s to %s", info.trial_id, path)
        t_h = prediction_horizon(info.params if info.variant is not None else None)
        return _Open(info=info, stream=stream, path=path, t_h=t_h, params_sent=bool(params),
                     frames=[], path_xy=[], last_flush=time.monotonic())

    def _finalize(self, cur: _Open, state: str, reason: str | None,
                  end_info: TrialInfo | None = None) -> None:
        try:
            self._flush(cur)
            outcome: dict[str, Any] = dict(state=state, ticks=cur.ticks, duration_s=cur.t_last,
                                           dropped_ticks=self.dropped)
            if reason:
                outcome["reason"] = reason
            if end_info is not None and end_info.variant is not None:
                outcome["variant"] = str(end_info.variant)
                if not cur.params_sent and end_info.params:
                    cur.stream.send_property("params", rr.AnyValues(**_plain(end_info.params)))
            cur.stream.send_property("outcome", rr.AnyValues(**outcome))
            text = "\n".join(f"- {k}: {v}" for k, v in outcome.items())
            cur.stream.log("trial/outcome", rr.TextDocument(f"# Outcome\n\n{text}",
                                                            media_type="text/markdown"),
                           static=True)
            cur.stream.flush(timeout_sec=10.0)
        finally:
            cur.stream.disconnect()
            self.written[cur.info.trial_id] = cur.path
            log.info("recording of trial %s finalized (%s, %d ticks)", cur.info.trial_id,
                     state, cur.ticks)

    def _flush(self, cur: _Open) -> None:
        cur.last_flush = time.monotonic()
        frames, cur.frames = cur.frames, []
        if not frames:
            return
        send = _yielding(cur.stream.send_columns)
        t = np.array([f.t for f in frames])
        idx = [rr.TimeColumn(TIMELINE, duration=t)]
        cur.ticks += len(frames)
        cur.t_last = float(t[-1])

        pose = np.array([[f.x, f.y, f.theta] for f in frames])
        zeros = np.zeros(len(frames))
        quat = np.stack([zeros, zeros, np.sin(pose[:, 2] / 2), np.cos(pose[:, 2] / 2)], axis=1)
        send("world/robot", idx, rr.Transform3D.columns(
            translation=np.column_stack([pose[:, :2], zeros]), quaternion=quat))

        for f in frames[:: self.path_every]:
            cur.path_xy.append((f.x, f.y))
        if cur.path_xy and cur.path_xy[-1] != (frames[-1].x, frames[-1].y):
            cur.path_xy.append((frames[-1].x, frames[-1].y))
        path = np.column_stack([np.array(cur.path_xy), np.full(len(cur.path_xy), 0.02)])
        send("world/path", [rr.TimeColumn(TIMELINE, duration=t[-1:])],
             rr.LineStrips3D.columns(strips=[path], colors=[(250, 200, 0)]))

        self._send_changes(cur, frames)
        self._send_peds(cur, frames, idx)
        self._send_forces(cur, frames)
        self._send_scalars(cur, frames, idx)

    def _send_changes(self, cur: _Open, frames: list[Frame]) -> None:
        """Walls and goal are logged only when they change (and on the first tick)."""
        for f in frames:
            if cur.walls is None or not np.array_equal(cur.walls, f.walls):
                cur.walls = f.walls
                strips = np.concatenate([f.walls, np.zeros(f.walls.shape[:2] + (1,))], axis=2)
                _yielding(cur.stream.send_columns)(
                    "world/walls", [rr.TimeColumn(TIMELINE, duration=[f.t])],
                    rr.LineStrips3D.columns(strips=strips, colors=np.tile((40, 40, 40), (len(strips), 1)))
                    .partition([len(strips)]))
            if f.goal is not None and (cur.goal is None or not np.array_equal(cur.goal, f.goal)):
                cur.goal = f.goal
                _yielding(cur.stream.send_columns)(
                    "world/goal", [rr.TimeColumn(TIMELINE, duration=[f.t])],
                    rr.Points3D.columns(positions=[[f.goal[0], f.goal[1], 0.0]], radii=[0.15],
                                        colors=[(46, 160, 67)]))

    def _send_peds(self, cur: _Open, frames: list[Frame], idx) -> None:
        counts = [len(f.ped_pos) for f in frames]
        pos = _xyz(np.concatenate([f.ped_pos for f in frames]).reshape(-1, 2))
        vel = _xyz(np.concatenate([f.ped_vel for f in frames]).reshape(-1, 2))
        ids = np.concatenate([f.ped_ids for f in frames]).astype(np.int64).reshape(-1)
        send = _yielding(cur.stream.send_columns)
        send("world/peds", idx, [
            *rr.Points3D.columns(positions=pos, radii=np.full(len(pos), PED_RADIUS),
                                 labels=[f"ped {i}" for i in ids]).partition(counts),
            *rr.AnyValues.columns(ped_id=ids).partition(counts)])
        send("world/peds/velocity", idx,
             rr.Arrows3D.columns(origins=pos, vectors=vel).partition(counts))
        strips = np.stack([pos, pos + vel * cur.t_h], axis=1)  # (ΣN, 2, 3)
        send("world/peds/prediction", idx,
             rr.LineStrips3D.columns(strips=strips).partition(counts))

    def _send_forces(self, cur: _Open, frames: list[Frame]) -> None:
        nav = [f for f in frames if f.force is not None]
        if not nav:
            return
        idx = [rr.TimeColumn(TIMELINE, duration=np.array([f.t for f in nav]))]
        per_kind = {
            "desired": [_ran(f.f_des)[None] for f in nav],
            "social": [_ran(f.f_soc) for f in nav],
            "boundary": [_ran(f.f_bnd) for f in nav],
            "total": [_ran(f.force)[None] for f in nav],
        }
        for kind, rows in per_kind.items():
            counts = [len(r) for r in rows]
            raw = np.concatenate(rows).reshape(-1, 2)
            origins = np.repeat(np.array([[f.x, f.y, 0.3] for f in nav]), counts, axis=0)
            vectors = _xyz(display_vectors(raw, **ARROW_SCALE))
            _yielding(cur.stream.send_columns)(f"world/forces/{kind}", idx, [
                *rr.Arrows3D.columns(origins=origins, vectors=vectors,
                                     colors=np.tile(FORCE_COLORS[kind], (len(raw), 1))).partition(counts),
                *rr.AnyValues.columns(fx=raw[:, 0], fy=raw[:, 1]).partition(counts)])

    def _send_scalars(self, cur: _Open, frames: list[Frame], idx) -> None:
        values = {name: np.array([f.scalar(name) for f in frames]) for name in SCALARS}
        for name, column in values.items():
            _yielding(cur.stream.send_columns)(f"scalars/{name}", idx,
                                               rr.Scalars.columns(scalars=column))


def _yielding(send):
    """``send`` followed by a GIL hand-over: a batch is ~20 calls of ~0.4 ms each, and a
    thread waiting for the GIL (the control loop, waking for its tick) would otherwise
    wait up to the 5 ms switch interval."""
    def call(*args, **kwargs):
        send(*args, **kwargs)
        time.sleep(0)
    return call


def _plain(values: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in values.items() if isinstance(v, (int, float, str, bool))}


def _xyz(xy: np.ndarray, z: float = 0.0) -> np.ndarray:
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return np.column_stack([xy, np.full(len(xy), z)])

