"""Live 3D view of what the navigator "feels" (viser), in the server's process.

``ViserView`` is a ``TickSink``. ``on_tick`` only stores the latest record (and keeps
the running trial's ticks for replay); the view's own thread draws at ``rate_hz``
and recomputes the force field (``nav_core.field.force_field``, one vectorized call
for the whole grid) at ``field_hz``. Frames arriving faster than that are dropped,
so the control loop never waits for the browser.

Scene (world frame ``odom``, z up): corridor walls, the robot as an oriented box
with a heading arrow, pedestrians as cylinders with velocity arrows and
constant-velocity predictions over T_h, the force arrows on the robot (desired,
each social, each boundary, total F; colours from ``app.common.palette``, as in the legend),
the robot's path, and a grid of field arrows. Arrow lengths are log-scaled (or
normalized per frame) so SFM's ~10² N and TSFM's ~10⁵ N fields both stay readable.
The drawing itself is ``app.view.draw.SceneDrawer``.

GUI (``view.gui``, an ``app.view.gui.ViewGui`` made at ``start()``; its controls typed in
``view.gui.handles``): layer toggles, field scaling; in simulation a variant selector
and sliders (α, β, T_cr, β_T, T_h, σ) that call ``on_params_change(variant, params) ->
bool`` — False or an exception refuses the change and the controls revert; every
change is logged (``param_log``). Controls are disabled while a trial runs. Replay:
pick a finished trial, scrub its time series (``load_series(trial_id) -> ReplaySeries``).

Run it alone (no server): ``python -m app.view`` drives a simulated passing
scenario through ``nav_core.navigate`` (``app.view.demo``).
"""

from __future__ import annotations

import collections
import functools
import logging
import threading
import time
from collections.abc import Callable
from urllib.parse import quote

import viser

from app.control.ticks import TickRecord, TrialInfo
from app.view.draw import SceneDrawer
from app.view.guard import ViewGuard, ViewPolicy
from app.view.gui import SLIDERS, ViewGui
from app.view.scene import Frame, ReplaySeries, frame_from_tick, params_from_mapping, series_from_ticks
from nav_core.navigators import PAPER_VARIANTS
from nav_core.params import Params, Variant, params_for

log = logging.getLogger("pedsafe.view")

ParamsCallback = Callable[[Variant, Params], bool]
SeriesLoader = Callable[[int], "ReplaySeries | None"]
NavSource = Callable[[], "tuple[Variant, Params] | None"]

MAX_TICKS_KEPT = 50 * 600  # 10 min of one trial at 50 Hz, for replay
TRIALS_KEPT = 5


class ViserView:
    """The viser server plus everything drawn in it; a ``TickSink``.

    ``host``/``port``: where to serve (viser takes the next free port if busy: read
    ``port`` after ``start()``). ``simulated``: show the navigator controls.
    ``on_params_change``, ``load_series``, ``nav_source``: see the module docstring
    (``nav_source() -> (variant, params)`` is what the navigator runs now; the field
    of a blinded trial needs it). ``blinded() -> bool``: whether the study hides the
    variant, which then is not named before the trial's own info says it may be.
    ``blind_view``: while ``blinded()``, also hide what tells the variants apart (the force
    field and its magnitude, the force arrows, the predictions: ``draw.BLIND_LAYERS``);
    ``pedsafe serve --view-blinded``. ``variant``/``params``: the controls' start values.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8080, *, simulated: bool = True,
                 on_params_change: ParamsCallback | None = None,
                 load_series: SeriesLoader | None = None, nav_source: NavSource | None = None,
                 blinded: Callable[[], bool] | None = None, blind_view: bool = False,
                 variant: Variant | str = Variant.SFM, params: Params | None = None,
                 rate_hz: float = 20.0, field_hz: float = 10.0, grid_spacing: float = 0.3,
                 label: str = "pedsafe view", guard: ViewPolicy | None = None) -> None:
        if not (rate_hz > 0 and field_hz > 0):
            raise ValueError("rate_hz, field_hz: must be > 0")
        self.host, self._requested_port, self.label = host, int(port), label
        self.simulated = simulated
        self.rate_hz, self.field_hz, self.grid_spacing = float(rate_hz), float(field_hz), grid_spacing
        self._on_params_change = on_params_change
        self._load_series = load_series
        self._nav_source = nav_source
        self._blinded = blinded
        self.blind_view = bool(blind_view)
        self.variant = Variant(variant)
        self.params = params_for(self.variant, params) if params is None else params
        self.param_log: list[dict] = []
        self.frames_drawn = 0
        self.fields_computed = 0
        self.ticks_seen = 0
        self.server: viser.ViserServer | None = None
        self._latest: TickRecord | None = None
        self._latest_frame_src: TickRecord | None = None
        self._latest_frame: Frame | None = None
        self._trial: TrialInfo | None = None
        self._trial_ticks: collections.deque = collections.deque(maxlen=MAX_TICKS_KEPT)
        # Finished trials kept for replay: their ticks, turned into a ReplaySeries only
        # when asked (building thousands of frames at trial end would hog the GIL).
        self._finished: collections.OrderedDict[int, Callable[[], ReplaySeries]] = \
            collections.OrderedDict()
        self._events: collections.deque = collections.deque()
        self._replay: ReplaySeries | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._nav_lock = threading.RLock()  # one navigator change at a time
        self.gui: ViewGui | None = None
        self.drawer: SceneDrawer | None = None
        # Origins, edit rights and message rates of its clients (app/view/guard.py); None:
        # unguarded (``python -m app.view`` on its own, the tests of the drawing).
        self.guard = None if guard is None else ViewGuard(guard)

    # ---- lifecycle ---------------------------------------------------------------
    def start(self) -> ViserView:
        if self.server is not None:
            return self
        self.server = viser.ViserServer(host=self.host, port=self._requested_port,
                                        label=self.label, verbose=False)
        if self.guard is not None:
            self.guard.attach(self.server)
        self.drawer = SceneDrawer(self.server, grid_spacing=self.grid_spacing)
        source = self._nav_source() if self._nav_source is not None else None
        if source is not None:
            self.variant, self.params = Variant(source[0]), source[1]
        self.gui = ViewGui(self.server.gui, self.drawer, simulated=self.simulated, variant=self.variant,
                           params=self.params, on_nav_change=self._on_gui_change,
                           on_load=lambda tid: self._events.append(("load", tid)),
                           on_redraw=lambda: self._events.append(("redraw",)), on_live=self.leave_replay)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="pedsafe-view", daemon=True)
        self._thread.start()
        log.info("viser view on %s", self.url)
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self.server is not None:
            self.server.stop()
            self.server = None

    @property
    def port(self) -> int:
        if self.server is None:
            raise RuntimeError("view not started")
        return self.server.get_port()

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        return f"http://{host}:{self.port}/"

    def edit_url(self, base: str, token: str) -> str:
        """The view at ``base`` (``http://host:port/``) with edit rights: its page told to
        open its websocket with the experimenter's ``token`` (app/view/guard.py)."""
        ws = base.replace("http://", "ws://", 1).replace("https://", "wss://", 1)
        return f"{base}?websocket={quote(f'{ws}?token={token}', safe='')}"

    # ---- hooks the server wires ------------------------------------------------------
    def set_variant_control(self, callback: ParamsCallback | None) -> None:
        self._on_params_change = callback

    def set_replay_loader(self, loader: SeriesLoader | None) -> None:
        self._load_series = loader

    def set_nav_source(self, source: NavSource | None) -> None:
        self._nav_source = source

    def set_nav(self, variant: Variant | str, params: Params) -> None:
        """Show what the navigator now runs (changed elsewhere); calls no callback."""
        self.variant, self.params = Variant(variant), params
        if self.gui is not None:
            self.gui.show_nav(self.variant, self.params)

    def request_change(self, variant: Variant | str, params: Params, source: str = "gui") -> bool:
        """Apply a navigator change through ``on_params_change``; revert the GUI if refused."""
        variant = Variant(variant)
        with self._nav_lock:
            accepted, reason = True, None
            if self._trial is not None:
                accepted, reason = False, "a trial is running"
            elif self._on_params_change is not None:
                try:
                    accepted = bool(self._on_params_change(variant, params))
                    reason = None if accepted else "refused by the server"
                except Exception as exc:
                    accepted, reason = False, str(exc) or type(exc).__name__
            entry = {"time": time.time(), "variant": variant.value, "params": params.as_dict(),
                     "accepted": accepted, "reason": reason, "source": source}
            self.param_log.append(entry)
            log.info("navigator change %s %s: %s%s", variant.value,
                     {k: getattr(params, k) for k in SLIDERS},
                     "accepted" if accepted else "refused", f" ({reason})" if reason else "")
            if accepted:
                self.variant, self.params = variant, params
            if self.gui is not None:
                self.gui.show_nav(self.variant, self.params)  # on refusal this puts the old values back
                self.gui.nav_status(f"Last change: **{'applied' if accepted else 'refused'}**"
                                    f"{' — ' + reason if reason else ''}")
            return accepted

    def _on_gui_change(self, _event: object) -> None:
        gui = self.gui
        if gui is None or gui.applying:
            return
        try:
            variant, params = gui.chosen(self.params)
        except ValueError as exc:
            self.param_log.append({"time": time.time(), "accepted": False, "reason": str(exc),
                                   "source": "gui"})
            log.info("navigator change refused: %s", exc)
            gui.show_nav(self.variant, self.params)
            gui.nav_status(f"Last change: **refused** — {exc}")
            return
        self.request_change(variant, params, source="gui")

    def _status_replay(self, text: str) -> None:
        if self.gui is not None:
            self.gui.replay_status(text)

    def _hiding(self) -> bool:
        return self.blind_view and self._blinded is not None and bool(self._blinded())

    def _update_status(self, frame: Frame, variant: Variant | None, hiding: bool = False) -> None:
        pttc = frame.scalar("pttc")
        dist = frame.scalar("distance")
        if self._replay is not None:
            head = f"**Replay** trial {self._replay.trial_id}"
        elif self._trial is not None:
            head = f"**{self._trial.title}** (code {self._trial.variant_code})"
        else:
            head = f"**{frame.mode}**"
        if self._trial is not None:
            hide = self._trial.variant is None
        else:  # armed or counting down: the trial's info (and its blinding) is not in yet
            hide = self._nav_source is not None and self._nav_source() is not None \
                and self._blinded is not None and self._blinded()
        shown = variant.value if variant is not None and not (hide or hiding) else "hidden"
        assert self.gui is not None and self.drawer is not None  # the view thread runs after start()
        self.gui.status(
            f"{head} · t = {frame.t:5.1f} s · navigator {shown}  \n"
            f"v = {frame.v:4.2f} m/s · ω = {frame.omega:+4.2f} rad/s · "
            f"PTTC = {'–' if pttc != pttc else f'{pttc:4.1f} s'} · "
            f"d = {'–' if dist != dist else f'{dist:4.2f} m'}  \n"
            + ("blinded view: field, forces and predictions hidden" if hiding else
               f"field max {self.drawer.last_field_max:,.0f} N · {self.drawer.last_field_ms:4.1f} ms"))

    # ---- TickSink (control thread: O(1)) -------------------------------------------------
    def on_trial_start(self, info: TrialInfo) -> None:
        self._trial = info
        self._trial_ticks = collections.deque(maxlen=MAX_TICKS_KEPT)
        self._events.append(("start", info))

    def on_tick(self, record: TickRecord) -> None:
        self._latest = record
        self.ticks_seen += 1
        if self._trial is not None:
            self._trial_ticks.append(record)

    def on_trial_end(self, info: TrialInfo, state: str, reason: str | None) -> None:
        ticks, self._trial = self._trial_ticks, None
        self._events.append(("end", info, state, reason, ticks))

    # ---- replay ------------------------------------------------------------------------
    def load_replay(self, trial_id: int) -> bool:
        """Show finished trial ``trial_id`` with the time scrubber; False if unknown."""
        build = self._finished.get(int(trial_id))
        series = build() if build is not None else None
        if series is None and self._load_series is not None:
            try:
                series = self._load_series(int(trial_id))
            except Exception as exc:  # the loader reads files: report, do not crash the GUI
                log.warning("replay of trial %s failed: %s", trial_id, exc)
                series = None
        if series is None:
            self._status_replay(f"No saved time series for trial {trial_id}.")
            return False
        self.show_replay(series)
        return True

    def show_replay(self, series: ReplaySeries) -> None:
        if self._trial is not None:
            self._status_replay("A trial is running; replay is available once it ends.")
            return
        self._replay = series
        if self.gui is not None:
            self.gui.open_replay(series)
        shown = series.variant.value if series.variant is not None else "hidden"
        self._status_replay(f"Replaying trial {series.trial_id} ({len(series.frames)} frames, "
                            f"{series.duration:.1f} s, variant {shown}).")
        self._events.append(("redraw",))

    def leave_replay(self) -> None:
        self._replay = None
        if self.gui is not None:
            self.gui.close_replay()

    # ---- view thread ---------------------------------------------------------------------
    def _run(self) -> None:
        period, field_period = 1.0 / self.rate_hz, 1.0 / self.field_hz
        next_t = time.monotonic()
        last_field = -1e9
        drawn: object = None        # frame the scene shows
        field_of: object = None     # frame the field arrows were computed for
        last_status = 0.0
        # blind_view and the study blinded: read at start and at 4 Hz (it is a store query)
        hiding, last_blind = self._hiding(), time.monotonic()
        assert self.drawer is not None  # start() made it before this thread
        self.drawer.set_blind(hiding)
        while not self._stop.is_set():
            now = time.monotonic()
            if now < next_t:
                self._stop.wait(next_t - now)
                continue
            next_t = max(next_t + period, now)
            try:
                while self._events:
                    self._handle_event(self._events.popleft())
                    drawn = field_of = None
                frame, variant, params = self._current(now, period)
                if frame is None:
                    continue
                if now - last_blind > 0.25:
                    last_blind = now
                    if hiding != self._hiding():
                        hiding = not hiding
                        self.drawer.set_blind(hiding)
                        drawn = field_of = None  # redrawn, and said so, at once
                        last_status = 0.0
                # Half a period of slack keeps the field at field_hz on a rate_hz grid.
                field_due = not hiding and field_of is not frame and now - last_field >= field_period - period / 2
                if frame is drawn and not field_due:
                    continue  # nothing new: frames faster than rate_hz were dropped
                if field_due:
                    last_field, field_of = now, frame
                    self.fields_computed += 1
                path = self._replay.path_until(frame.t) if self._replay is not None else None
                assert self.drawer is not None  # start() made it before this thread
                self.drawer.draw(frame, variant, params, field=field_due, path_xy=path)
                self.frames_drawn += 1
                drawn = frame
                if now - last_status > 0.25:
                    last_status = now
                    self._update_status(frame, variant, hiding)
            except Exception:  # a drawing bug must not kill the view thread
                log.exception("view: drawing failed")
                self._stop.wait(1.0)

    def _current(self, now: float, period: float):
        """(frame, variant, params) to draw now: the replay's, or the latest tick's."""
        series = self._replay
        if series is not None and self.gui is not None:
            return series.at(self.gui.replay_time(series, period)), series.variant, series.params
        rec = self._latest
        if rec is None:
            return None, None, None
        if self._latest_frame_src is rec:
            frame = self._latest_frame
        else:
            frame = _frame(rec)
            self._latest_frame_src, self._latest_frame = rec, frame
        variant, params = self._nav_now()
        return frame, variant, params

    def _nav_now(self) -> tuple[Variant | None, Params | None]:
        trial = self._trial
        source = self._nav_source() if self._nav_source is not None else None
        if trial is not None:
            params = params_from_mapping(trial.params) or (source[1] if source else None)
            # A study's own navigator has no force field to draw (None: the field is off).
            variant = (Variant(trial.variant) if trial.variant in PAPER_VARIANTS else None) \
                if trial.variant is not None else (source[0] if source else None)
            return variant, params or self.params
        if source is not None:
            return source
        return self.variant, self.params

    def _handle_event(self, ev: tuple) -> None:
        if ev[0] == "start":
            info: TrialInfo = ev[1]
            self._replay = None
            assert self.drawer is not None  # start() made it before this thread
            self.drawer.clear_path()
            if self.gui is not None:
                self.gui.lock_controls(True)
            self._status_replay(f"{info.title} running (code {info.variant_code}).")
        elif ev[0] == "load":
            self.load_replay(ev[1])
        elif ev[0] == "redraw":
            pass
        elif ev[0] == "end":
            info, state, reason, ticks = ev[1], ev[2], ev[3], ev[4]
            if self.gui is not None:
                self.gui.lock_controls(False)
            if ticks:
                meta = {"participant_code": info.participant_code,
                        "variant_code": info.variant_code, "state": state, "reason": reason}
                self._finished[info.trial_id] = functools.partial(
                    series_from_ticks, info.trial_id, list(ticks), variant=info.variant,
                    params=params_from_mapping(info.params), info=meta)
                while len(self._finished) > TRIALS_KEPT:
                    self._finished.popitem(last=False)
            if self.gui is not None:
                self.gui.offer_replay(info.trial_id)
            self._status_replay(f"{info.title} {state}"
                                f"{' (' + reason + ')' if reason else ''}; load it to replay.")


def _frame(rec: TickRecord) -> Frame:
    return frame_from_tick(rec)
