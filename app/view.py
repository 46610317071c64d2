"""Live 3D view of what the navigator "feels" (viser), in the server's process.

``ViserView`` is a ``TickSink``. ``on_tick`` only stores the latest record (and keeps
the running trial's ticks for replay); the view's own thread draws at ``rate_hz``
and recomputes the force field (``nav_core.field.force_field``, one vectorized call
for the whole grid) at ``field_hz``. Frames arriving faster than that are dropped,
so the control loop never waits for the browser.

Scene (world frame ``odom``, z up): corridor walls, the robot as an oriented box
with a heading arrow, pedestrians as cylinders with velocity arrows and
constant-velocity predictions over T_h, the force arrows on the robot (desired,
each social, each boundary, total F; colours in ``FORCE_COLORS`` and the legend),
the robot's path, and a grid of field arrows. Arrow lengths are log-scaled (or
normalized per frame) so SFM's ~10² N and TSFM's ~10⁵ N fields both stay readable.

GUI: layer toggles, field scaling; in simulation a variant selector and sliders
(α, β, T_cr, β_T, T_h, σ) that call ``on_params_change(variant, params) -> bool`` —
False or an exception refuses the change and the controls revert; every change is
logged (``param_log``). Controls are disabled while a trial runs. Replay: pick a
finished trial, scrub its time series (``load_series(trial_id) -> ReplaySeries``).

Run it alone (no server): ``python -m app.view --demo`` drives a simulated passing
scenario through ``nav_core.navigate``.
"""

from __future__ import annotations

import collections
import functools
import logging
import threading
import time
from typing import Callable

import numpy as np
import viser

from app.ticks import TickRecord, TrialInfo
from app.view_draw import FIELD_HIGH, FIELD_LOW, LAYERS, SceneDrawer
from app.view_scene import (FORCE_COLORS, Frame, ReplaySeries, frame_from_tick,
                            params_from_mapping, series_from_ticks)
from nav_core.field import SCALINGS
from nav_core.params import Params, Variant, params_for

log = logging.getLogger("pedsafe.view")

ParamsCallback = Callable[[Variant, Params], bool]
SeriesLoader = Callable[[int], "ReplaySeries | None"]
NavSource = Callable[[], "tuple[Variant, Params] | None"]

# Slider name → (label, min, max, step); the Params field of the same name.
SLIDERS = {
    "alpha": ("α [N]", 0.0, 500.0, 0.5),
    "beta": ("β [m]", 0.1, 5.0, 0.05),
    "t_cr": ("T_cr [s]", 0.0, 6.0, 0.05),
    "beta_t": ("β_T [s]", 0.05, 2.0, 0.01),
    "t_h": ("T_h [s]", 0.0, 5.0, 0.1),
    "sigma": ("σ [N]", 10.0, 500.0, 1.0),
}
MAX_TICKS_KEPT = 50 * 600  # 10 min of one trial at 50 Hz, for replay
TRIALS_KEPT = 5


class ViserView:
    """The viser server plus everything drawn in it; a ``TickSink``.

    ``host``/``port``: where to serve (viser takes the next free port if busy: read
    ``port`` after ``start()``). ``simulated``: show the navigator controls.
    ``on_params_change``, ``load_series``, ``nav_source``: see the module docstring
    (``nav_source() -> (variant, params)`` is what the navigator runs now; the field
    of a blinded trial needs it). ``variant``/``params``: the controls' start values.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8080, *, simulated: bool = True,
                 on_params_change: ParamsCallback | None = None,
                 load_series: SeriesLoader | None = None, nav_source: NavSource | None = None,
                 variant: Variant | str = Variant.SFM, params: Params | None = None,
                 rate_hz: float = 20.0, field_hz: float = 10.0, grid_spacing: float = 0.3,
                 label: str = "pedsafe view") -> None:
        if not (rate_hz > 0 and field_hz > 0):
            raise ValueError("rate_hz, field_hz: must be > 0")
        self.host, self._requested_port, self.label = host, int(port), label
        self.simulated = simulated
        self.rate_hz, self.field_hz, self.grid_spacing = float(rate_hz), float(field_hz), grid_spacing
        self._on_params_change = on_params_change
        self._load_series = load_series
        self._nav_source = nav_source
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
        self._gui_lock = threading.RLock()
        self._applying = False
        self.gui: dict = {}
        self.drawer: SceneDrawer | None = None

    # ---- lifecycle ---------------------------------------------------------------
    def start(self) -> "ViserView":
        if self.server is not None:
            return self
        self.server = viser.ViserServer(host=self.host, port=self._requested_port,
                                        label=self.label, verbose=False)
        self.drawer = SceneDrawer(self.server, grid_spacing=self.grid_spacing)
        source = self._nav_source() if self._nav_source is not None else None
        if source is not None:
            self.variant, self.params = Variant(source[0]), source[1]
        self._build_gui()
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
        self._sync_controls()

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
        g = self.gui
        with self._gui_lock:
            self._applying = True
            try:
                g["scrub"].max = max(series.duration, 1e-3)
                g["scrub"].min = series.frames[0].t
                g["scrub"].value = series.frames[0].t
                g["scrub"].disabled = False
                g["play"].disabled = False
            finally:
                self._applying = False
        shown = series.variant.value if series.variant is not None else "hidden"
        self._status_replay(f"Replaying trial {series.trial_id} ({len(series.frames)} frames, "
                            f"{series.duration:.1f} s, variant {shown}).")
        self._events.append(("redraw",))

    def leave_replay(self) -> None:
        self._replay = None
        self.gui["play"].value = False
        self.gui["scrub"].disabled = True
        self._status_replay("Live.")

    # ---- view thread ---------------------------------------------------------------------
    def _run(self) -> None:
        period, field_period = 1.0 / self.rate_hz, 1.0 / self.field_hz
        next_t = time.monotonic()
        last_field = -1e9
        drawn: object = None        # frame the scene shows
        field_of: object = None     # frame the field arrows were computed for
        last_status = 0.0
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
                # Half a period of slack keeps the field at field_hz on a rate_hz grid.
                field_due = field_of is not frame and now - last_field >= field_period - period / 2
                if frame is drawn and not field_due:
                    continue  # nothing new: frames faster than rate_hz were dropped
                if field_due:
                    last_field, field_of = now, frame
                    self.fields_computed += 1
                path = self._replay.path_until(frame.t) if self._replay is not None else None
                self.drawer.draw(frame, variant, params, field=field_due, path_xy=path)
                self.frames_drawn += 1
                drawn = frame
                if now - last_status > 0.25:
                    last_status = now
                    self._update_status(frame, variant)
            except Exception:  # a drawing bug must not kill the view thread
                log.exception("view: drawing failed")
                self._stop.wait(1.0)

    def _current(self, now: float, period: float):
        """(frame, variant, params) to draw now: the replay's, or the latest tick's."""
        series = self._replay
        if series is not None:
            g = self.gui
            if g["play"].value:
                t = g["scrub"].value + period
                if t > series.frames[-1].t:
                    t = series.frames[0].t
                with self._gui_lock:
                    self._applying = True
                    try:
                        g["scrub"].value = t
                    finally:
                        self._applying = False
            return series.at(g["scrub"].value), series.variant, series.params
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
            variant = Variant(trial.variant) if trial.variant is not None else (
                source[0] if source else None)
            return variant, params or self.params
        if source is not None:
            return source
        return self.variant, self.params

    def _handle_event(self, ev: tuple) -> None:
        if ev[0] == "start":
            info: TrialInfo = ev[1]
            self._replay = None
            self.drawer.clear_path()
            self._lock_controls(True)
            self._status_replay(f"Trial {info.trial_id} running (code {info.variant_code}).")
        elif ev[0] == "load":
            self.load_replay(ev[1])
        elif ev[0] == "redraw":
            pass
        elif ev[0] == "end":
            info, state, reason, ticks = ev[1], ev[2], ev[3], ev[4]
            self._lock_controls(False)
            if ticks:
                meta = {"participant_code": info.participant_code,
                        "variant_code": info.variant_code, "state": state, "reason": reason}
                self._finished[info.trial_id] = functools.partial(
                    series_from_ticks, info.trial_id, list(ticks), variant=info.variant,
                    params=params_from_mapping(info.params), info=meta)
                while len(self._finished) > TRIALS_KEPT:
                    self._finished.popitem(last=False)
            self.gui["trial_id"].value = int(info.trial_id)
            self._status_replay(f"Trial {info.trial_id} {state}"
                                f"{' (' + reason + ')' if reason else ''}; load it to replay.")

    # ---- GUI ---------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui, g = self.server.gui, self.gui
        gui.configure_theme(control_width="medium",
                            show_share_button=False, dark_mode=False)
        g["status"] = gui.add_markdown("Waiting for the control loop ...")
        g["legend"] = gui.add_html(legend_html())
        with gui.add_folder("Layers"):
            for name in LAYERS:
                box = gui.add_checkbox(name.capitalize(), initial_value=True)
                box.on_update(lambda ev, name=name: self.drawer.set_layer(name, ev.target.value))
                g[f"layer_{name}"] = box
            g["follow"] = gui.add_checkbox("Follow robot", initial_value=True,
                                           hint="keep the robot at the centre of the view")
            g["follow"].on_update(lambda ev: setattr(self.drawer, "follow", ev.target.value))
            g["scaling"] = gui.add_dropdown("Field scale", SCALINGS, initial_value="log",
                                            hint="log: length ~ log(1+|f|/1 N), saturating at "
                                                 "10⁴ N; normalized: per-frame max")
            g["scaling"].on_update(lambda ev: setattr(self.drawer, "field_scaling", ev.target.value))
        if self.simulated:
            with gui.add_folder("Navigator (simulation)"):
                g["variant"] = gui.add_dropdown("Variant", [v.value for v in Variant],
                                                initial_value=self.variant.value)
                g["variant"].on_update(self._on_gui_change)
                for name, (label, lo, hi, step) in SLIDERS.items():
                    value = float(np.clip(getattr(self.params, name), lo, hi))
                    g[name] = gui.add_slider(label, min=lo, max=hi, step=step, initial_value=value)
                    g[name].on_update(self._on_gui_change)
                g["nav_status"] = gui.add_markdown("Changes apply live; locked during trials.")
        with gui.add_folder("Replay"):
            g["trial_id"] = gui.add_number("Trial", initial_value=0, min=0, step=1)
            g["load"] = gui.add_button("Load trial")
            g["load"].on_click(lambda ev: self._events.append(("load", int(g["trial_id"].value))))
            g["scrub"] = gui.add_slider("Time [s]", min=0.0, max=1.0, step=0.02,
                                        initial_value=0.0, disabled=True)
            g["scrub"].on_update(lambda ev: None if self._applying else self._events.append(("redraw",)))
            g["play"] = gui.add_checkbox("Play", initial_value=False, disabled=True)
            g["live"] = gui.add_button("Back to live")
            g["live"].on_click(lambda ev: self.leave_replay())
            g["replay_status"] = gui.add_markdown("Live.")

    def _on_gui_change(self, event) -> None:
        if self._applying:
            return
        g = self.gui
        try:
            variant = Variant(g["variant"].value)
            params = self.params.replace(**{n: float(g[n].value) for n in SLIDERS})
        except ValueError as exc:
            self.param_log.append({"time": time.time(), "accepted": False, "reason": str(exc),
                                   "source": "gui"})
            log.info("navigator change refused: %s", exc)
            self._sync_controls()
            g["nav_status"].content = f"Last change: **refused** — {exc}"
            return
        self.request_change(variant, params, source="gui")

    def _status_replay(self, text: str) -> None:
        if "replay_status" in self.gui:
            self.gui["replay_status"].content = text

    def _update_status(self, frame: Frame, variant: Variant | None) -> None:
        pttc = frame.scalar("pttc")
        dist = frame.scalar("distance")
        if self._replay is not None:
            head = f"**Replay** trial {self._replay.trial_id}"
        elif self._trial is not None:
            head = f"**Trial {self._trial.trial_id}** (code {self._trial.variant_code})"
        else:
            head = f"**{frame.mode}**"
        shown = variant.value if variant is not None and (
            self._trial is None or self._trial.variant is not None) else "hidden"
        self.gui["status"].content = (
            f"{head} · t = {frame.t:5.1f} s · navigator {shown}  \n"
            f"v = {frame.v:4.2f} m/s · ω = {frame.omega:+4.2f} rad/s · "
            f"PTTC = {'–' if pttc != pttc else f'{pttc:4.1f} s'} · "
            f"d = {'–' if dist != dist else f'{dist:4.2f} m'}  \n"
            f"field max {self.drawer.last_field_max:,.0f} N · {self.drawer.last_field_ms:4.1f} ms")

    def _lock_controls(self, locked: bool) -> None:
        for name in ("variant", *SLIDERS):
            if name in self.gui:
                self.gui[name].disabled = locked
        for name in ("load", "trial_id"):
            self.gui[name].disabled = locked

    def _sync_controls(self) -> None:
        if not self.gui or "variant" not in self.gui:
            return
        with self._gui_lock:
            self._applying = True
            try:
                self.gui["variant"].value = self.variant.value
                for name in SLIDERS:
                    self.gui[name].value = float(getattr(self.params, name))
            finally:
                self._applying = False

    def request_change(self, variant: Variant | str, params: Params, source: str = "gui") -> bool:
        """Apply a navigator change through ``on_params_change``; revert the GUI if refused."""
        variant = Variant(variant)
        with self._gui_lock:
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
            self._sync_controls()  # on refusal this puts the old values back
            if "nav_status" in self.gui:
                self.gui["nav_status"].content = (
                    f"Last change: **{'applied' if accepted else 'refused'}**"
                    f"{' — ' + reason if reason else ''}")
            return accepted


def _frame(rec: TickRecord) -> Frame:
    return frame_from_tick(rec)


def legend_html() -> str:
    def swatch(rgb) -> str:
        return (f'<span style="display:inline-block;width:0.9em;height:0.9em;margin-right:0.4em;'
                f'background:rgb{tuple(rgb)};vertical-align:middle"></span>')

    rows = [(FORCE_COLORS["desired"], "desired f_des (eq. 6)"),
            (FORCE_COLORS["social"], "social f_soc,j, one per pedestrian"),
            (FORCE_COLORS["boundary"], "boundary f_bnd,k, one per wall"),
            (FORCE_COLORS["total"], "total F"),
            (FIELD_HIGH, "field: social + boundary at each grid point"),
            ((120, 60, 160), "pedestrian velocity / prediction over T_h")]
    items = "".join(f"<div>{swatch(c)}{t}</div>" for c, t in rows)
    return (f'<div style="font-size:0.8em;line-height:1.5">{items}'
            f'<div style="color:#666">Arrow length ∝ log(1 + |f| / 1 N), full at 10⁴ N; '
            f'field colour grey→orange on the same scale.</div></div>')


class DemoWorld:
    """A tiny world for running the view without the server: the robot and one
    constant-velocity pedestrian walking toward each other in a 3.2 m hall
    (the paper's facing trial, shortened). ``tick()`` runs ``nav_core.navigate``."""

    def __init__(self, variant: Variant | str = Variant.PTSFM, params: Params | None = None,
                 *, length: float = 14.0, ped_speed: float = 1.2, ped_y: float = 0.2) -> None:
        from nav_core.scenarios import hall

        self.variant = Variant(variant)
        self.params = params_for(self.variant, params)
        self.walls = hall(-2.0, length + 2.0, 3.2)
        self.goal = np.array([length - 2.0, 0.0])
        self.length, self.ped_speed, self.ped_y = length, ped_speed, ped_y
        self.trial_id = 0
        self.reset()

    def reset(self) -> None:
        from nav_core.state import RobotState

        self.t = 0.0
        self.robot = RobotState(0.0, 0.0, 0.0, 0.0, 0.0)
        self.ped = np.array([[self.length, self.ped_y]])
        self.ped_v = np.array([[-self.ped_speed, 0.0]])

    def set_nav(self, variant: Variant, params: Params) -> bool:
        self.variant, self.params = Variant(variant), params
        return True

    def nav(self) -> tuple[Variant, Params]:
        return self.variant, self.params

    def done(self) -> bool:
        return bool(np.hypot(*(self.goal - self.robot.position)) < 0.5 or self.t > 30.0)

    def tick(self, dt: float = 0.02, mode: str = "trial", trial_id: int | None = None) -> TickRecord:
        from nav_core import navigate
        from nav_core.dynamics import step_pose
        from nav_core.state import RobotState
        from robot_link.base import Health, Observation

        t0 = time.perf_counter()
        r = self.robot
        out = navigate(r, self.ped, self.ped_v, self.walls, self.goal, self.params,
                       self.variant, dt)
        obs = Observation(t=self.t, robot=r, ped_pos=self.ped.copy(), ped_vel=self.ped_v.copy(),
                          ped_ids=np.arange(len(self.ped)), walls=self.walls, goal=self.goal,
                          stamp_odom=self.t, stamp_peds=self.t, stamp_walls=self.t)
        x, y, th = step_pose(r.x, r.y, r.theta, out.v_cmd, out.omega_cmd, dt)
        self.robot = RobotState(x, y, th, out.v_cmd, out.omega_cmd)
        self.ped = self.ped + self.ped_v * dt
        rec = TickRecord(t=self.t, obs=obs, nav=out, v_cmd=out.v_cmd, omega_cmd=out.omega_cmd,
                         mode=mode, health=Health(True, True, False, 0.0, 0.0),
                         compute_s=time.perf_counter() - t0, period_s=dt, trial_id=trial_id)
        self.t += dt
        return rec

    def info(self, blinded: bool = False) -> TrialInfo:
        return TrialInfo(trial_id=self.trial_id, participant_code="DEMO", variant_code="A",
                         variant=None if blinded else self.variant.value,
                         params=self.params.as_dict(), simulated=True)


def main(argv: list[str] | None = None) -> int:
    """``python -m app.view [--host H] [--port P] [--seconds S]``: the view alone, driven
    by ``DemoWorld`` trials back to back (sliders change the demo navigator)."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m app.view", description=main.__doc__)
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=8080)
    ap.add_argument("--seconds", type=float, default=0.0, help="stop after S s (0: run forever)")
    ap.add_argument("--variant", default="PTSFM", choices=[v.value for v in Variant])
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    world = DemoWorld(args.variant)
    view = ViserView(args.host, args.port, on_params_change=world.set_nav, nav_source=world.nav,
                     variant=world.variant, params=world.params).start()
    print(f"pedsafe view: {view.url}", flush=True)
    t_end = time.monotonic() + args.seconds if args.seconds > 0 else float("inf")
    try:
        while time.monotonic() < t_end:
            world.trial_id += 1
            world.reset()
            view.on_trial_start(world.info())
            next_t = time.monotonic()
            while not world.done() and time.monotonic() < t_end:
                view.on_tick(world.tick(trial_id=world.trial_id))
                next_t += 0.02
                time.sleep(max(0.0, next_t - time.monotonic()))
            view.on_trial_end(world.info(), "finished", None)
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        view.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
