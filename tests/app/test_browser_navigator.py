"""In a real browser (Debian chromium via playwright): a study's own navigator shows in the
console's study settings as one more variant and is chosen with a real click."""

from __future__ import annotations

import httpx
import pytest

from tests.app.browser_util import browser, live_server, shot

PASSWORD = "browser-navigator-password"
SPEC = "nav_core.examples.velocity_obstacle:VelocityObstacle"
pytestmark = pytest.mark.timeout(600)


def test_the_study_form_offers_and_saves_a_navigator_of_ones_own(tmp_path):
    with live_server(tmp_path / "data", password=PASSWORD, time_scale=4.0, view=False, rerun=False) as srv, \
            browser() as chromium:
        api = httpx.Client(base_url=srv.url, timeout=30)
        h = {"Authorization": "Bearer " + api.post("/api/login", json={"password": PASSWORD}).json()["token"]}
        r = api.put("/api/study", json={"navigators": {"VO": SPEC}}, headers=h)
        assert r.status_code == 200 and r.json()["variants"] == ["SFM", "TSFM", "PSFM", "PTSFM"]

        page = chromium.new_context(viewport={"width": 1440, "height": 1000}).new_page()
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(srv.url + "/console.html")
        page.fill("#password", PASSWORD)
        page.click("#login-form button[type=submit]")
        page.wait_for_selector("#app:not([hidden])")
        page.click("#study-details summary")
        vo = page.locator("#study-variants input[value=VO]")
        vo.wait_for()
        assert not vo.is_checked() and vo.get_attribute("name") == "variant"
        vo.check()  # a real click on the checkbox
        page.locator("#study-variants input[value=PSFM]").uncheck()
        page.click("#study-form button[type=submit]")
        # A selector, not a script: the console's Content-Security-Policy forbids eval.
        page.wait_for_selector("#study-status.ok:has-text('Settings saved')")
        page.click("#study-params summary:text('Navigator · VO')")
        assert SPEC in page.inner_text("#study-params")  # what runs, instead of a parameter grid
        shot(page, "navigator-study-settings", full_page=False)
        st = api.get("/api/study", headers=h).json()
        assert st["variants"] == ["SFM", "TSFM", "PTSFM", "VO"] and st["navigators"] == {"VO": SPEC}
        assert st["blinded"] and st["codes"] is None and len(st["letters"]) == 4
        assert errors == []
