"""One force palette for every picture: the 3D view, the recordings, the figures and the console."""

from __future__ import annotations

import json
import re

import httpx
from matplotlib.colors import to_rgb

from app.analysis import trial_plot
from app.common.palette import FORCE_COLORS, FORCE_HEX
from app.recording import writer
from app.view import draw, gui
from tests.app.browser_util import browser, live_server

PASSWORD = "palette-test-pw"
KINDS = ("desired", "social", "boundary", "total")


def test_the_rgb_colours_are_the_hex_ones_as_matplotlib_reads_them():
    assert set(FORCE_HEX) == set(KINDS)
    for kind in KINDS:
        assert FORCE_COLORS[kind] == tuple(round(255 * c) for c in to_rgb(FORCE_HEX[kind]))


def test_the_view_the_legend_the_recordings_and_the_trial_plot_use_the_palette():
    assert draw.FORCE_COLORS is FORCE_COLORS and gui.FORCE_COLORS is FORCE_COLORS
    assert writer.FORCE_COLORS is FORCE_COLORS
    assert {"f_des": FORCE_HEX["desired"], "f_soc": FORCE_HEX["social"],
                             "f_bnd": FORCE_HEX["boundary"], "force": FORCE_HEX["total"]} == trial_plot.FORCE_COLOURS
    legend = gui.legend_html()
    for kind in KINDS:
        assert "rgb({}, {}, {})".format(*FORCE_COLORS[kind]) in legend, kind


def test_the_console_draws_and_labels_forces_in_the_served_palette(tmp_path):
    with live_server(tmp_path / "data", password=PASSWORD) as srv:
        r = httpx.get(f"{srv.url}/js/palette.js")
        assert r.status_code == 200 and "javascript" in r.headers["content-type"]
        served = json.loads(re.search(r"Object\.freeze\((\{.*\})\)", r.text).group(1))
        assert served == FORCE_HEX
        with browser() as chromium:
            page = chromium.new_page()
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(srv.url + "/console.html")
            page.fill("#password", PASSWORD)
            page.click("#login-form button[type=submit]")
            page.wait_for_selector("#app:not([hidden])")
            page.wait_for_function("() => document.querySelector('[data-force=social]').style.background !== ''")
            shown = page.evaluate("""async () => {
              const { FORCE_COLORS } = await import("./js/topview.js");
              const swatches = {};
              for (const el of document.querySelectorAll("[data-force]"))
                swatches[el.dataset.force] = getComputedStyle(el).backgroundColor;
              return { arrows: FORCE_COLORS, swatches }; }""")
            assert not errors, errors
    assert shown["arrows"] == {"des": FORCE_HEX["desired"], "soc": FORCE_HEX["social"],
                               "bnd": FORCE_HEX["boundary"], "total": FORCE_HEX["total"]}
    assert shown["swatches"] == {k: "rgb({}, {}, {})".format(*FORCE_COLORS[k]) for k in KINDS}
