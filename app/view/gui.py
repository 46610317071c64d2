"""The viser GUI panel of the live view: its controls, typed, and the lock that guards them.

``ViewGui`` is a component of ``app.view.viser_view.ViserView`` (``view.gui``), built at
``start()`` on the viser server's ``GuiApi``. It builds the panel (status line, legend,
layer toggles, field scaling; in simulation the variant selector and the ``SLIDERS``; the
replay controls), keeps the handles in ``GuiHandles`` and updates them for the view. What
the controls mean stays with the view, which passes callbacks in: ``on_nav_change`` (a
variant or slider moved), ``on_load`` (a trial id to replay), ``on_redraw`` (the scrubber
moved) and ``on_live`` (back to live). The view then decides and calls back ``show_nav``,
``lock_controls``, ``open_replay`` ... Why the lock and ``applying``: viser runs a handle's
update callbacks when the server itself sets its value, so every programmatic update runs
under ``lock`` with ``applying`` set, and the callbacks ignore what they see then.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser

from app.common.palette import FORCE_COLORS
from app.view.draw import FIELD_HIGH, LAYERS, SceneDrawer
from app.view.scene import ReplaySeries
from nav_core.field import SCALINGS
from nav_core.params import Params, Variant

log = logging.getLogger("pedsafe.view")

# Slider name → (label, min, max, step); the Params field of the same name.
SLIDERS = {
    "alpha": ("α [N]", 0.0, 500.0, 0.5),
    "beta": ("β [m]", 0.1, 5.0, 0.05),
    "t_cr": ("T_cr [s]", 0.0, 6.0, 0.05),
    "beta_t": ("β_T [s]", 0.05, 2.0, 0.01),
    "t_h": ("T_h [s]", 0.0, 5.0, 0.1),
    "sigma": ("σ [N]", 10.0, 500.0, 1.0),
}


@dataclass(frozen=True)
class NavControls:
    """The navigator's controls (simulation only): variant, one slider per ``SLIDERS`` entry."""

    variant: viser.GuiDropdownHandle[str]
    sliders: Mapping[str, viser.GuiSliderHandle[float]]
    status: viser.GuiMarkdownHandle


@dataclass(frozen=True)
class ReplayControls:
    trial_id: viser.GuiNumberHandle[int]
    load: viser.GuiButtonHandle
    scrub: viser.GuiSliderHandle[float]  # trial time [s]
    play: viser.GuiCheckboxHandle
    live: viser.GuiButtonHandle
    status: viser.GuiMarkdownHandle


@dataclass(frozen=True)
class GuiHandles:
    status: viser.GuiMarkdownHandle
    legend: viser.GuiHtmlHandle
    layers: Mapping[str, viser.GuiCheckboxHandle]  # one per app.view.draw.LAYERS
    follow: viser.GuiCheckboxHandle
    scaling: viser.GuiDropdownHandle[str]
    nav: NavControls | None  # None: a real robot's navigator is not changed from the view
    replay: ReplayControls


class ViewGui:
    """The panel on ``api`` (see the module docstring); ``handles`` are its controls."""

    def __init__(self, api: viser.GuiApi, drawer: SceneDrawer, *, simulated: bool,
                 variant: Variant, params: Params, on_nav_change: Callable[[Any], None],
                 on_load: Callable[[int], None], on_redraw: Callable[[], None],
                 on_live: Callable[[], None]) -> None:
        self.lock = threading.RLock()
        self.applying = False
        api.configure_theme(control_width="medium", show_share_button=False, dark_mode=False)
        status = api.add_markdown("Waiting for the control loop ...")
        legend = api.add_html(legend_html())
        with api.add_folder("Layers"):
            layers = {}
            for name in LAYERS:
                box = api.add_checkbox(name.capitalize(), initial_value=True)
                box.on_update(lambda ev, name=name: drawer.set_layer(name, ev.target.value))
                layers[name] = box
            follow = api.add_checkbox("Follow robot", initial_value=True,
                                      hint="keep the robot at the centre of the view")
            follow.on_update(lambda ev: setattr(drawer, "follow", ev.target.value))
            scaling = api.add_dropdown("Field scale", SCALINGS, initial_value="log",
                                       hint="log: length ~ log(1+|f|/1 N), saturating at "
                                            "10⁴ N; normalized: per-frame max")
            scaling.on_update(lambda ev: setattr(drawer, "field_scaling", ev.target.value))
        nav = None
        if simulated:
            with api.add_folder("Navigator (simulation)"):
                chooser = api.add_dropdown("Variant", [v.value for v in Variant], initial_value=variant.value)
                chooser.on_update(on_nav_change)
                sliders = {}
                for name, (label, lo, hi, step) in SLIDERS.items():
                    value = float(np.clip(getattr(params, name), lo, hi))
                    sliders[name] = api.add_slider(label, min=lo, max=hi, step=step, initial_value=value)
                    sliders[name].on_update(on_nav_change)
                nav = NavControls(chooser, sliders, api.add_markdown("Changes apply live; locked during trials."))
        with api.add_folder("Replay"):
            trial_id = api.add_number("Trial", initial_value=0, min=0, step=1)
            load = api.add_button("Load trial")
            load.on_click(lambda ev: on_load(int(trial_id.value)))
            scrub = api.add_slider("Time [s]", min=0.0, max=1.0, step=0.02, initial_value=0.0, disabled=True)
            scrub.on_update(lambda ev: None if self.applying else on_redraw())
            play = api.add_checkbox("Play", initial_value=False, disabled=True)
            live = api.add_button("Back to live")
            live.on_click(lambda ev: on_live())
            replay = ReplayControls(trial_id, load, scrub, play, live, api.add_markdown("Live."))
        self.handles = GuiHandles(status, legend, layers, follow, scaling, nav, replay)

    @contextlib.contextmanager
    def quietly(self) -> Iterator[None]:
        """Set controls from here without their callbacks taking it for a user's change."""
        with self.lock:
            self.applying = True
            try:
                yield
            finally:
                self.applying = False

    # ---- the navigator's controls ------------------------------------------------------
    def chosen(self, params: Params) -> tuple[Variant, Params]:
        """The variant and ``params`` with the sliders' values; ValueError if invalid."""
        nav = self.handles.nav
        assert nav is not None  # only their own callbacks ask
        return Variant(nav.variant.value), params.replace(**{n: float(s.value) for n, s in nav.sliders.items()})

    def show_nav(self, variant: Variant, params: Params) -> None:
        """Put the navigator's controls on ``variant`` and ``params``."""
        nav = self.handles.nav
        if nav is None:
            return
        with self.quietly():
            nav.variant.value = variant.value
            for name, slider in nav.sliders.items():
                slider.value = float(getattr(params, name))

    def nav_status(self, text: str) -> None:
        if self.handles.nav is not None:
            self.handles.nav.status.content = text

    def lock_controls(self, locked: bool) -> None:
        """Disable what must not change while a trial runs (navigator, replay loading)."""
        nav, replay = self.handles.nav, self.handles.replay
        if nav is not None:
            for handle in (nav.variant, *nav.sliders.values()):
                handle.disabled = locked
        replay.load.disabled = locked
        replay.trial_id.disabled = locked

    # ---- status and replay ---------------------------------------------------------------
    def status(self, text: str) -> None:
        self.handles.status.content = text

    def replay_status(self, text: str) -> None:
        self.handles.replay.status.content = text

    def open_replay(self, series: ReplaySeries) -> None:
        """The scrubber over ``series``' time, at its start; play enabled."""
        r = self.handles.replay
        with self.quietly():
            r.scrub.max = max(series.duration, 1e-3)
            r.scrub.min = series.frames[0].t
            r.scrub.value = series.frames[0].t
            r.scrub.disabled = False
            r.play.disabled = False

    def close_replay(self) -> None:
        r = self.handles.replay
        r.play.value = False
        r.scrub.disabled = True
        self.replay_status("Live.")

    def replay_time(self, series: ReplaySeries, period: float) -> float:
        """The scrubber's time [s]; while playing, first advanced by ``period`` [s] (looping)."""
        scrub = self.handles.replay.scrub
        if self.handles.replay.play.value:
            t = scrub.value + period
            if t > series.frames[-1].t:
                t = series.frames[0].t
            with self.quietly():
                scrub.value = t
        return scrub.value

    def offer_replay(self, trial_id: int) -> None:
        self.handles.replay.trial_id.value = int(trial_id)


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
