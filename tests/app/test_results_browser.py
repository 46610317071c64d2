"""The results page's per-participant view in real chromium (playwright, real clicks),
blinded and unblinded, against a live server over a study written straight into the
store (synthetic metrics and ratings: no simulation needed). Screenshots go to
test-artifacts/ (17-*, 18-*, 19-*)."""

from __future__ import annotations

import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from tests.app.browser_util import browser, live_server, shot

PASSWORD = "results-browser-password"
pytestmark = pytest.mark.timeout(900)


def fill_study(data: Path, participants: int = 6, repeats: int = 2) -> None:
    """A simulated study with every trial rated: T_p raised by PTTC, ratings by PTTC."""
    from app.store.repository import Store

    store = Store.open(data)
    try:
        store.set_simulated(True)
        store.update_study({"repeats": repeats})
        rng = np.random.default_rng(5)
        for i in range(participants):
            p = store.add_participant(dict(code=f"SIM-{i + 1:02d}", age=30, gender="female", experience="some",
                                           trust=4, consent=True), simulated=True)
            u = rng.normal()
            for tr in store.trials(p.id):
                pttc = "T" in tr.variant
                now = time.time()
                metrics = {"T_p": 2 + u + 0.8 * pttc + rng.normal(0, 0.5), "v_vic": 0.5 + 0.05 * rng.normal(),
                           "D_min": 1 + 0.1 * rng.normal(), "D_lat": 0.8 + 0.1 * rng.normal(),
                           "rho_max": abs(rng.normal())}
                store.transition(tr.id, "arm", armed_at=now, params={}, simulated=True)
                store.transition(tr.id, "start", started_at=now)
                store.transition(tr.id, "finish", ended_at=now + 10, end_reason="goal", metrics=metrics)
                mean = 3 + 0.5 * u + pttc
                store.rate(tr.id, {k: int(np.clip(round(mean + rng.normal(0, 0.8)), 1, 5))
                                      for k in ("comfort", "smoothness", "distance", "speed")}, simulated=True)
    finally:
        store.close()


@pytest.fixture(scope="module")
def chromium():
    with browser() as b:
        yield b


def login(page, url: str) -> None:
    page.goto(url + "/results.html")
    page.wait_for_selector("#login-panel:not([hidden])")
    page.fill("#password", PASSWORD)
    page.click("#login-form button[type=submit]")
    page.wait_for_selector("#results:not([hidden])", timeout=300_000)


def test_results_page_per_participant_view_blinded_and_unblinded(tmp_path, chromium):
    data = tmp_path / "study"
    fill_study(data)
    errors: list[str] = []
    with live_server(data, password=PASSWORD, time_scale=4.0) as srv:
        c = httpx.Client(base_url=srv.url, timeout=600)
        h = {"Authorization": f"Bearer {c.post('/api/login', json={'password': PASSWORD}).json()['token']}"}
        ctx = chromium.new_context(viewport={"width": 1440, "height": 1000}, accept_downloads=True)
        page = ctx.new_page()
        page.on("pageerror", lambda e: errors.append(f"page error: {e}"))

        # ---------------------------------------------------------------- blinded (the default)
        login(page, srv.url)
        res = c.get("/api/results", headers=h).json()
        a = res["analysis"]
        assert a["blinded"] and a["variants"] == ["A", "B", "C", "D"]
        assert page.is_visible("#view-repeated") and not page.is_visible("#view-paper")
        heads = page.locator("#agg thead th").all_inner_texts()
        assert heads[2:] == ["A", "B", "C", "D"]
        body = page.inner_text("#view-repeated")
        assert not any(name in body for name in ("SFM", "PSFM", "TSFM"))
        assert page.locator("#paired tbody tr[data-pair]").count() == len(a["paired"]) == 9 * 6
        assert "blinded" in page.inner_text("#factorial")
        page.wait_for_function("() => ['fig-participants', 'fig-interaction', 'fig-likert']"
                               ".every(id => document.getElementById(id).naturalWidth > 0)", timeout=300_000)
        shot(page, "17-results-per-participant-blinded")

        # ---------------------------------------------------------------- unblinded
        assert c.put("/api/study", json={"blinded": False}, headers=h).status_code == 200
        page.click("#reload")
        page.wait_for_function("() => document.querySelectorAll('#agg thead th')[2].textContent === 'SFM'",
                               timeout=300_000)
        res = c.get("/api/results", headers=h).json()
        a = res["analysis"]
        assert res["table2"]["label"] == "as in the paper (trials pooled)"
        for t in a["paired"]:
            row = page.locator(f"#paired tbody tr[data-key='{t['key']}'][data-pair='{t['a']}-{t['b']}']")
            cells = row.locator("td").all_inner_texts()
            assert cells[0] == f"{t['a']} → {t['b']}" and cells[1] == str(t["n"])
            if t["p"] is not None:
                shown = cells[4]
                assert shown == "< 0.001" if t["p"] < 0.001 else abs(float(shown) - t["p"]) <= 0.0005 + 1e-9
            if t["p_holm"] is not None and t["p_holm"] >= 0.001:
                assert abs(float(cells[5]) - t["p_holm"]) <= 0.0005 + 1e-9
        pttc = next(x for x in a["factorial"]["T_p"]["terms"] if x["term"] == "pttc")
        est = page.locator("#factorial tr[data-key='T_p'][data-term='pttc'] td").nth(1).inner_text()
        assert abs(float(est.split()[0].replace("[", "")) - pttc["estimate"]) <= 0.0005 + 1e-9
        assert pttc["p"] < 0.05  # the planted PTTC effect is found
        page.wait_for_function("() => ['fig-participants', 'fig-interaction', 'fig-likert']"
                               ".every(id => document.getElementById(id).naturalWidth > 0)", timeout=300_000)
        shot(page, "18-results-per-participant")

        # ---------------------------------------------------------------- the paper's view, one click away
        page.click("#tab-paper")
        page.wait_for_selector("#view-paper:not([hidden])")
        assert not page.is_visible("#view-repeated")
        assert page.get_attribute("#tab-paper", "aria-selected") == "true"
        assert "as in the paper (trials pooled)" in page.inner_text("#t2-title").lower()
        first = page.locator("#table2 tbody tr:has(th[scope=row])").nth(0).locator("td").all_inner_texts()
        row = res["table2"]["rows"][0]
        s = res["summaries"]
        want = f"{s['SFM'][row['key']]['median']:.2f} / {s['PSFM'][row['key']]['median']:.2f}"
        assert first[0] == want  # medians beside U, p and r_rb
        page.wait_for_function("() => ['fig-metrics', 'fig-ratings']"
                               ".every(id => document.getElementById(id).naturalWidth > 0)", timeout=300_000)
        shot(page, "19-results-paper-view")
        with page.expect_download() as dl:
            page.click("[data-export=tex]")
        assert r"\begin{tabular}" in Path(dl.value.path()).read_text()
        page.click("#tab-repeated")
        page.wait_for_selector("#view-repeated:not([hidden])")
        page.close()
    assert not errors, errors
