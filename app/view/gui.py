"""The viser GUI panel of the live view: its controls and the navigator changes they make.

``ViewGui`` is the part of ``app.view.viser_view.ViserView`` that builds the panel (status line,
legend, layer toggles, field scaling; in simulation the variant selector and the
``SLIDERS``; the replay controls) and keeps it in step with the navigator:
``request_change`` applies a change through ``on_params_change`` and reverts the
controls when it is refused, logging every attempt in ``param_log``. It is a mixin:
the state it reads (``server``, ``drawer``, ``gui``, ``variant``, ``params``,
``_trial``, ``_replay``, ``_events``, ``_gui_lock``, ``_applying`` ...) belongs to
``ViserView``.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from app.view.draw import FIELD_HIGH, LAYERS
from app.view.scene import FORCE_COLORS, Frame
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


class ViewGui:
    """GUI construction and control sync of ``ViserView`` (see the module docstring)."""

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
            head = f"**{self._trial.title}** (code {self._trial.variant_code})"
        else:
            head = f"**{frame.mode}**"
        if self._trial is not None:
            hide = self._trial.variant is None
        else:  # armed or counting down: the trial's info (and its blinding) is not in yet
            hide = self._nav_source is not None and self._nav_source() is not None \
                and self._blinded is not None and self._blinded()
        shown = variant.value if variant is not None and not hide else "hidden"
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
