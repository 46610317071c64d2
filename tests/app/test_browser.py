"""End to end in a real browser: Debian chromium driven by playwright against a live server.

The server is the real app (uvicorn in a thread, SQLite in a temp dir, the embedded
simulated robot at a fast time scale). The test registers a participant through the
console form (client-side and server-side validation shown per field), runs two
trials with the 3-2-1 start, rates both on the survey page at tablet width, drives by
teleop with the deadman, stops a running trial with the space-bar E-STOP and sees the
telemetry speed reach 0, and opens the results. Screenshots go to test-artifacts/.
"""

from __future__ import annotations

import csv
import io
import re
import sys
from pathlib import Path

import httpx
import pytest

from tests.app.browser_util import Api, browser, live_server, shot, wait_until

PASSWORD = "browser-test-password"
TIME_SCALE = 4.0
VARIANT_NAMES = ("SFM", "TSFM", "PSFM", "PTSFM")
pytestmark = pytest.mark.timeout(900)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with live_server(tmp_path_factory.mktemp("browser") / "data", password=PASSWORD,
                     time_scale=TIME_SCALE, rerun=True) as srv:
        yield srv


@pytest.fixture(scope="module")
def chromium():
    with browser() as b:
        yield b


def new_page(chromium, width, height, errors):
    ctx = chromium.new_context(viewport={"width": width, "height": height}, accept_downloads=True)
    page = ctx.new_page()
    page.on("pageerror", lambda e: errors.append(f"page error: {e}"))
    # Failed requests are logged by chromium as console errors; the expected ones (a wrong
    # password's 401, an absent 3D view's 404) are checked by the assertions instead.
    page.on("console", lambda m: errors.append(f"console error: {m.text}")
            if m.type == "error" and "Failed to load resource" not in m.text else None)
    return page


def robot_v(page) -> float | None:
    """The robot's speed [m/s] as the console's telemetry readout shows it (None: no tick yet)."""
    raw = page.get_attribute("#h-robot", "data-v")
    return float(raw) if raw not in (None, "") else None


def stopped(page) -> bool:
    v = robot_v(page)
    return v is not None and abs(v) < 0.005


def test_study_end_to_end(server, chromium):
    api = Api(server.url, PASSWORD)
    errors: list[str] = []
    page = new_page(chromium, 1440, 1000, errors)

    # ---------------------------------------------------------------- login
    page.goto(server.url + "/console.html")
    page.wait_for_selector("#login-panel:not([hidden])")
    page.fill("#password", "wrong")
    page.click("#login-form button[type=submit]")
    page.wait_for_selector("#login-status.error")
    assert "Wrong password" in page.inner_text("#login-status")
    page.fill("#password", PASSWORD)
    page.click("#login-form button[type=submit]")
    page.wait_for_selector("#app:not([hidden])")
    page.wait_for_function("() => document.getElementById('tele-rate').textContent.startsWith('live')")

    # ---------------------------------------------------------------- registration
    posts = []
    page.on("request",
            lambda r: posts.append(r) if r.method == "POST" and r.url.endswith("/api/participants") else None)
    page.click("#reg-form button[type=submit]")  # empty form: the browser's own checks
    for f in ("code", "age", "gender", "experience", "trust", "consent"):
        assert page.inner_text(f"[data-error-for={f}]").strip(), f
    assert posts == []  # nothing reached the server
    shot(page, "01-console-registration-errors", full_page=False)

    # Skip the browser checks: the server's 422 names the fields and the page shows them.
    page.evaluate("document.getElementById('reg-form').dataset.novalidateClient = '1'")
    page.fill("#reg-code", "P 01")
    page.fill("#reg-age", "15")
    page.select_option("#reg-gender", "female")
    page.select_option("#reg-experience", "some")
    page.check("input[name=trust][value='4']")
    page.click("#reg-form button[type=submit]")
    page.wait_for_function("() => document.querySelector('[data-error-for=age]').textContent.length > 0")
    assert len(posts) == 1
    assert "18" in page.inner_text("[data-error-for=age]")  # pydantic: >= 18
    assert page.inner_text("[data-error-for=code]").strip()
    assert page.inner_text("[data-error-for=consent]").strip()
    assert "server refused" in page.inner_text("#reg-status")
    page.evaluate("delete document.getElementById('reg-form').dataset.novalidateClient")

    page.fill("#reg-code", "P01")
    page.fill("#reg-age", "29")
    page.check("#reg-consent")
    page.click("#reg-form button[type=submit]")
    page.wait_for_selector("#reg-status.ok")
    page.wait_for_function("() => document.querySelectorAll('#schedule-table tbody tr').length === 20")
    assert page.inner_text("#trial-counter") == "Trial 1 of 20"
    people = api.get("/api/participants")
    assert [p["code"] for p in people] == ["P01"] and people[0]["age"] == 29
    # Duplicate code: 409 shown at the code field.
    page.fill("#reg-code", "P01")
    page.fill("#reg-age", "40")
    page.select_option("#reg-gender", "male")
    page.select_option("#reg-experience", "none")
    page.check("input[name=trust][value='2']")
    page.check("#reg-consent")
    page.click("#reg-form button[type=submit]")
    page.wait_for_function(
        "() => document.querySelector('[data-error-for=code]').textContent.includes('already exists')")
    page.fill("#reg-code", "P02")  # editing the field clears its error
    assert page.inner_text("[data-error-for=code]") == ""
    page.evaluate("document.getElementById('reg-form').reset()")

    survey_url = page.get_attribute("#survey-link", "href")
    assert survey_url and "survey.html?token=" in survey_url
    tablet = new_page(chromium, 768, 1024, errors)
    tablet.goto(survey_url)
    tablet.wait_for_selector("#message:not([hidden])")
    assert "wait" in tablet.inner_text("#message").lower()

    # ---------------------------------------------------------------- two trials, rated
    schedule = api.get(f"/api/participants/{people[0]['id']}")["schedule"]
    for i, ratings in enumerate(({"comfort": 4, "smoothness": 3, "distance": 5, "speed": 2},
                                 {"comfort": 2, "smoothness": 4, "distance": 3, "speed": 3})):
        tid = schedule[i]["trial_id"]
        page.wait_for_function(f"() => document.getElementById('trial-counter').textContent === 'Trial {i + 1} of 20'")
        page.click("#btn-arm")
        page.wait_for_selector("#trial-state.armed")
        assert api.trial(tid)["state"] == "armed"
        if i == 0:  # disarm returns the trial to the schedule; arm again
            page.click("#btn-disarm")
            page.wait_for_selector("#trial-state.scheduled")
            assert api.trial(tid)["state"] == "scheduled"
            page.click("#btn-arm")
            page.wait_for_selector("#trial-state.armed")
        page.click("#btn-start")
        page.wait_for_selector("#countdown:not([hidden])")
        if i == 0:
            shot(page, "02-console-countdown", full_page=False)
        page.wait_for_selector("#trial-state.running", timeout=30000)
        if i == 0:
            page.wait_for_function("() => document.getElementById('h-mode').textContent.startsWith('trial')")
            page.wait_for_timeout(1200)
            shot(page, "03-console-running", full_page=False)
        wait_until(lambda tid=tid: api.trial(tid)["state"] == "finished", 120, f"trial {tid} to finish")
        page.wait_for_selector("#trial-state.finished")
        tr = api.trial(tid)
        assert tr["end_reason"] in ("goal", "timeout") and tr["metrics"]
        if i == 0:
            shot(page, "04-console-finished", full_page=False)

        # The participant's tablet shows the trial (only "Trial k of n") within its polling.
        tablet.wait_for_selector("#survey-form:not([hidden])", timeout=15000)
        assert tablet.inner_text("#trial-title") == f"Trial {i + 1} of 20"
        text = tablet.inner_text("body")
        html = tablet.content()
        for name in VARIANT_NAMES:
            assert name not in html
        assert "variant" not in text.lower()
        if i == 0:
            shot(tablet, "05-survey-rate")
            tablet.click("#survey-form button[type=submit]")  # nothing chosen: all four flagged
            assert tablet.locator("fieldset.likert[aria-invalid=true]").count() == 4
            shot(tablet, "06-survey-missing")
        for k, v in ratings.items():
            tablet.click(f"#item-{k} .option:nth-child({v})")
        if i == 0:
            shot(tablet, "07-survey-filled")
        tablet.click("#survey-form button[type=submit]")
        tablet.wait_for_selector("#message:not([hidden])")
        assert "saved" in tablet.inner_text("#message")
        if i == 0:
            shot(tablet, "08-survey-thanks")
        wait_until(lambda tid=tid: api.trial(tid)["state"] == "rated", 30, "the rating to be stored")
        assert api.trial(tid)["ratings"] == ratings
        # One submission per trial: the server refuses a second one.
        tok = survey_url.split("token=")[1]
        again = httpx.post(f"{server.url}/api/trials/{tid}/survey", json=ratings,
                           headers={"Authorization": f"Bearer {tok}"})
        assert again.status_code == 409

    # After the confirmation the tablet goes back to waiting for the next finished trial.
    tablet.wait_for_function("() => document.getElementById('trial-title').textContent === '2 of 20 trials rated'")
    assert "next trial" in tablet.inner_text("#message")
    # The console lists each trial's files: the 50 Hz series and the rerun recording.
    link = page.wait_for_selector(f'tr[data-trial="{tid}"] a[href="/api/trials/{tid}/recording.rrd"]')
    assert link.inner_text() == "rerun"
    assert api.c.get(f"/api/trials/{tid}/recording.rrd", headers=api.h).content[:4] == b"RRF2"

    # ---------------------------------------------------------------- teleop with the deadman
    page.wait_for_function("() => document.getElementById('trial-counter').textContent === 'Trial 3 of 20'")
    page.click("#tele-title")  # focus out of any text field
    page.keyboard.down("KeyW")  # no deadman: the robot must not move
    page.wait_for_timeout(600)
    assert abs(robot_v(page) or 0.0) < 0.02
    page.keyboard.down("Shift")
    wait_until(lambda: (robot_v(page) or 0.0) > 0.05, 30, "teleop to move the robot")
    shot(page, "09-console-teleop", full_page=False)
    page.keyboard.up("Shift")  # deadman released: stops although W is still held
    wait_until(lambda: stopped(page), 30, "the robot to stop on deadman release")
    page.keyboard.up("KeyW")
    # The simulator senses at the tick: no sensor-to-command latency to show, and the console says so.
    assert "simulated" in page.text_content("#h-latency")
    # The simulator's, as served without --realtime: off.
    assert page.text_content("#h-realtime") == "off priority 0 (robot.toml [realtime] or serve --realtime)"
    # What it shows for a link's real-time report (app/web/routes/telemetry.py).
    shown = page.evaluate("""async () => {
      const { realtimeStatus } = await import("./js/telemetry.js");
      return [{ priority: 40, threads: ["pedsafe-control", "rx-0"], refused: null },
              { priority: 40, threads: [], refused: "EPERM: SCHED_FIFO needs CAP_SYS_NICE" },
              { priority: 40, threads: ["rx-0"], refused: "EPERM" },
              { priority: 40, threads: [], refused: null },
              { priority: 0, threads: [], refused: null }, null].map(realtimeStatus); }""")
    assert shown == [{"chip": "on", "text": "SCHED_FIFO 40 on 2 threads"},
                     {"chip": "off", "text": "refused: EPERM: SCHED_FIFO needs CAP_SYS_NICE"},
                     {"chip": "partial", "text": "SCHED_FIFO 40 on 1 thread; refused: EPERM"},
                     {"chip": "off", "text": "SCHED_FIFO 40 asked; no thread on it yet"},
                     {"chip": "off", "text": "priority 0 (robot.toml [realtime] or serve --realtime)"},
                     {"chip": None, "text": "— (this link has no real-time path)"}]

    # ---------------------------------------------------------------- E-STOP on a running trial
    tid3 = schedule[2]["trial_id"]
    page.click("#btn-arm")
    page.wait_for_selector("#trial-state.armed")
    page.click("#btn-start")
    page.wait_for_selector("#trial-state.running", timeout=30000)
    wait_until(lambda: (robot_v(page) or 0.0) > 0.1, 60, "the robot to drive in trial 3")
    page.click("#tele-title")
    page.keyboard.press("Space")
    page.wait_for_function("() => document.getElementById('estop-text').textContent.includes('LATCHED')")
    wait_until(lambda: stopped(page), 30, "telemetry speed 0 after E-STOP")
    page.wait_for_timeout(500)
    assert abs(robot_v(page)) < 0.005  # still stopped: latched
    wait_until(lambda: api.trial(tid3)["state"] == "aborted", 30, "trial 3 aborted by E-STOP")
    assert api.get("/api/health")["estop"] is True
    page.wait_for_selector(f"tr[data-trial='{tid3}'] .chip.aborted")
    assert page.is_disabled("#btn-arm")
    assert page.is_visible("#estop-clear")
    shot(page, "10-console-estop", full_page=False)
    page.click("#estop-clear")
    page.wait_for_function("() => document.getElementById('estop-text').textContent === 'E-STOP released'")
    assert api.get("/api/health")["estop"] is False
    # The aborted trial was re-queued at the end: still 20 planned, one extra row.
    page.wait_for_function("() => document.querySelectorAll('#schedule-table tbody tr').length === 21")

    # ---------------------------------------------------------------- unblind, results
    page.click("#study-details summary")
    page.uncheck("#study-blinded")
    page.once("dialog", lambda d: d.accept())  # "Unblind the study?"
    page.click("#study-form button[type=submit]")
    page.wait_for_selector("#study-status.ok")
    page.wait_for_function("() => document.querySelector('#schedule-table tbody tr td.mono').textContent.includes('·')")
    shot(page, "11-console-schedule")
    page.set_viewport_size({"width": 768, "height": 1024})
    page.wait_for_timeout(400)
    shot(page, "12-console-768", full_page=False)
    page.set_viewport_size({"width": 1440, "height": 1000})

    page.click("header a[href='results.html']")
    page.wait_for_selector("#results:not([hidden])")
    page.click("#tab-paper")  # the paper's pooled view, one click from the per-participant default
    page.wait_for_function(
        "() => ['fig-metrics', 'fig-ratings'].every(id => document.getElementById(id).naturalWidth > 0)",
        timeout=120000)
    res = api.get("/api/results")
    assert res["counts"]["rated_complete"] == 2
    assert "2 rated trials with all four items" in page.inner_text("#counts")
    rows = page.locator("#table2 tbody tr th[scope=row]")
    assert rows.count() == 9
    assert rows.nth(0).inner_text() == "Interaction comfort"
    alpha = res["cronbach_alpha"]["value"]
    alpha_text = page.inner_text("#alpha")
    assert (f"{alpha:.2f}" in alpha_text) if alpha is not None else ("not defined" in alpha_text)
    variants_run = {api.trial(schedule[i]["trial_id"])["variant"] for i in range(2)}
    summary_rows = page.locator("#summaries tbody th[scope=row]").all_inner_texts()
    assert variants_run <= set(summary_rows)
    shot(page, "13-results")

    with page.expect_download() as dl:
        page.click("#dl-csv")
    data = Path(dl.value.path()).read_text()
    table = list(csv.DictReader(io.StringIO(data)))
    assert len(table) == 21
    assert sorted(r["state"] for r in table if r["state"] in ("rated", "aborted")) == ["aborted", "rated", "rated"]
    rated = [r for r in table if r["state"] == "rated"]
    assert {r["variant"] for r in rated} == variants_run
    with page.expect_download() as dl:
        page.click("[data-dl=metrics][data-fmt=png]")
    assert Path(dl.value.path()).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with page.expect_download() as dl:
        page.click("[data-dl=ratings][data-fmt=pdf]")
    assert Path(dl.value.path()).read_bytes()[:5] == b"%PDF-"

    page.set_viewport_size({"width": 768, "height": 1024})
    page.wait_for_timeout(300)
    shot(page, "14-results-768", full_page=False)
    assert not errors, errors


def test_estop_space_bar_never_clicks_a_focused_button(server, chromium):
    """Space on a focused button that moves the robot (Start) triggers the E-STOP, not the
    button; on a button that does not (Abort) it presses the button, as Space does."""
    errors: list[str] = []
    page = new_page(chromium, 1440, 1000, errors)
    page.goto(server.url + "/console.html")
    page.fill("#password", PASSWORD)
    page.click("#login-form button[type=submit]")
    page.wait_for_selector("#app:not([hidden])")
    page.wait_for_function("() => document.getElementById('tele-rate').textContent.startsWith('live')")
    # A button that does not move the robot (a probe the page's refresh leaves alone) and Start.
    clicks = page.evaluate_handle("""() => { const n = {start: 0, probe: 0};
        const probe = document.createElement('button'); probe.id = 'probe'; probe.type = 'button';
        probe.textContent = 'probe'; document.getElementById('trial-title').after(probe);
        for (const k of ['start', 'probe']) document.getElementById(k === 'probe' ? 'probe' : `btn-${k}`)
          .addEventListener('click', () => n[k]++);
        return n; }""")
    page.focus("#logout")
    page.focus("#probe")
    page.keyboard.press("Space")
    assert clicks.evaluate("n => n.probe") == 1
    assert page.inner_text("#estop-text") == "E-STOP released"
    page.evaluate("document.getElementById('btn-start').disabled = false;")
    page.focus("#btn-start")
    page.keyboard.press("Space")
    page.wait_for_function("() => document.getElementById('estop-text').textContent.includes('LATCHED')")
    assert clicks.evaluate("n => n.start") == 0
    # Typing a space in a text field is just a space.
    page.click("#reg-code")
    page.keyboard.type("a b")
    assert page.input_value("#reg-code") == "a b"
    # Keyboard-only clear: Tab to the button, Enter.
    page.focus("#estop-clear")
    page.keyboard.press("Enter")
    page.wait_for_function("() => document.getElementById('estop-text').textContent === 'E-STOP released'")
    assert not errors, errors


def test_survey_rejects_bad_token(server, chromium):
    errors: list[str] = []
    page = new_page(chromium, 768, 1024, errors)
    page.goto(server.url + "/survey.html?token=not-a-token")
    page.wait_for_selector("#message:not([hidden])")
    assert "not valid" in page.inner_text("#message")
    assert page.is_hidden("#survey-form")
    page.goto(server.url + "/survey.html")
    page.wait_for_selector("#message:not([hidden])")
    assert "link" in page.inner_text("#message")
    assert not errors, errors


def test_console_embeds_the_3d_view_when_the_server_has_one(tmp_path, chromium):
    """With the viser view on, GET /api/view gives its URL and the console shows it in an iframe."""
    from tests.app.browser_util import free_port

    port = free_port()
    errors: list[str] = []
    with live_server(tmp_path / "data", password=PASSWORD, time_scale=TIME_SCALE, view=True,
                     view_port=port) as srv:
        url = httpx.get(f"{srv.url}/api/view").json()["url"]
        assert url == f"http://127.0.0.1:{port}/"
        assert httpx.get(url, timeout=30).status_code == 200  # viser serves its client
        page = new_page(chromium, 1440, 1000, errors)
        page.goto(srv.url + "/console.html")
        page.fill("#password", PASSWORD)
        page.click("#login-form button[type=submit]")
        page.wait_for_selector("#view-panel:not([hidden])")
        # The logged-in console embeds the view with edit rights: its websocket carries the
        # experimenter's token (the view's guard makes any other client read-only).
        src = page.get_attribute("#view-frame", "src")
        token = page.evaluate("() => sessionStorage.getItem('pedsafe.token')")
        assert src.startswith(url + "?websocket=")
        view = httpx.get(f"{srv.url}/api/view", headers={"Authorization": f"Bearer {token}"}).json()
        assert token and src == view["edit_url"]
        page.locator("#view-panel").scroll_into_view_if_needed()
        page.wait_for_timeout(3000)
        shot(page, "15-console-3d-view", full_page=False)
        page.close()
    assert not [e for e in errors if "WebGL" not in e], errors


def test_the_simulated_badge_follows_the_robots_own_flag(tmp_path, chromium):
    """A link that says whether it is simulated (ZenohLink: pedsafe emulate's liveliness
    token) is asked live: the console's SIMULATED badge comes and goes with it, no reload.
    The link is the simulator with that flag settable (the token itself is tested on real
    zenoh in tests/robot_link/test_zenoh_arm.py)."""
    from robot_link.sim_link import SimLink

    class FlaggedSimLink(SimLink):
        simulated = False

    links: list[FlaggedSimLink] = []

    def factory(config, scenario):
        links.append(FlaggedSimLink(scenario_name=scenario, time_scale=TIME_SCALE))
        return links[-1]

    errors: list[str] = []
    with live_server(tmp_path / "data", password=PASSWORD, time_scale=TIME_SCALE, link_factory=factory) as srv:
        api = Api(srv.url, PASSWORD)
        page = new_page(chromium, 1280, 900, errors)
        page.goto(srv.url + "/console.html")
        page.fill("#password", PASSWORD)
        page.click("#login-form button[type=submit]")
        page.wait_for_selector("#h-robot[data-v]")  # telemetry flowing
        assert page.is_hidden("#sim-badge") and api.get("/api/study")["simulated"] is False
        links[0].simulated = True  # the emulator's token appeared
        page.wait_for_selector("#sim-badge:not([hidden])", timeout=60_000)  # generous: a loaded machine
        assert api.get("/api/study")["simulated"] is True
        links[0].simulated = False  # ... and went: the real robot's trials are not simulated
        page.wait_for_selector("#sim-badge[hidden]", state="attached", timeout=60_000)
        assert api.get("/api/study")["simulated"] is False
        page.close()
    assert not errors, errors


def test_results_page_shows_the_statistics_of_a_simulated_campaign(tmp_path, chromium):
    """`pedsafe demo` data: the page's Table II, α and correlations equal GET /api/results."""
    import subprocess

    data = tmp_path / "demo"
    run = subprocess.run([sys.executable, "-m", "app.cli", "demo", "--data", str(data),
                          "--participants", "4", "--repeats", "1", "--workers", "1"],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    errors: list[str] = []
    with live_server(data, password=PASSWORD, time_scale=TIME_SCALE) as srv:
        api = Api(srv.url, PASSWORD)
        assert api.c.put("/api/study", json={"blinded": False}, headers=api.h).status_code == 200
        res = api.get("/api/results")
        assert res["simulated"] and res["counts"]["rated_complete"] == 16
        page = new_page(chromium, 1440, 1000, errors)
        page.goto(srv.url + "/results.html")
        page.wait_for_selector("#login-panel:not([hidden])")
        page.fill("#password", PASSWORD)
        page.click("#login-form button[type=submit]")
        page.wait_for_selector("#results:not([hidden])")
        page.click("#tab-paper")
        page.wait_for_function(
            "() => ['fig-metrics', 'fig-ratings'].every(id => document.getElementById(id).naturalWidth > 0)",
            timeout=120000)
        assert page.is_visible("#sim-note") and page.is_visible("#sim-badge")

        rows = page.locator("#table2 tbody tr:has(th[scope=row])")
        assert rows.count() == 9
        for i, row in enumerate(res["table2"]["rows"]):
            cells = rows.nth(i).locator("td").all_inner_texts()
            assert rows.nth(i).locator("th").inner_text() == row["label"]
            for comp in res["table2"]["comparisons"]:
                c = row["cells"][comp]
                a_name, b_name = comp.split(" vs ")
                med = [res["summaries"][v][row["key"]]["median"] for v in (a_name, b_name)]
                assert cells.pop(0) == " / ".join("—" if m is None else f"{m:.2f}" for m in med)
                if c["p"] is None:
                    assert cells.pop(0) == c["reason"], row["key"]
                    continue
                r_txt, p_txt, u_txt, n_txt = cells[:4]
                del cells[:4]
                # Shown rounded (JS toFixed rounds ties away from zero, Python to even).
                assert abs(float(r_txt) - c["r_rb"]) <= 0.005 + 1e-9, (row["key"], comp)
                if c["p"] < 0.001:
                    assert p_txt == "< 0.001"
                else:
                    assert abs(float(p_txt) - c["p"]) <= 0.0005 + 1e-9, (row["key"], comp)
                assert abs(float(u_txt) - c["U"]) <= 0.05 + 1e-9
                assert n_txt == f"{c['n_a']} / {c['n_b']}"
            assert cells == [], row["key"]
        a = res["cronbach_alpha"]["value"]
        shown = re.search(r"items: (-?[0-9.]+)", page.inner_text("#alpha"))
        assert a is not None and shown and abs(float(shown.group(1)) - a) <= 0.005 + 1e-9
        corr = page.locator("#corr tbody tr")
        for i in range(4):
            for j in range(4):
                txt = corr.nth(i).locator("td").nth(j).inner_text()
                want = 1.0 if i == j else (res["correlations"]["pearson"][i][j] if i < j
                                           else res["correlations"]["spearman"][i][j])
                if want is None:
                    assert txt == "—"
                else:
                    assert abs(float(txt) - want) <= 0.005 + 1e-9, (i, j)
        shot(page, "16-results-simulated-campaign")
        page.close()
    assert not errors, errors


def test_the_consoles_estop_reaches_the_robot_while_the_main_server_is_stuck(tmp_path, chromium):
    """The console presses by both routes: with the main server's event loop blocked (4 s),
    a real click on E-STOP still zeroes the robot, through the E-STOP's own listener, and the
    page shows that listener's answer before the main server is back."""
    import threading
    import time

    from tests.app.estop_support import TimedSimLink, running_trial, zero_run_start

    link = TimedSimLink("facing", seed=0, time_scale=1.0)
    errors: list[str] = []
    with live_server(tmp_path / "data", password=PASSWORD, time_scale=1.0, estop_port=0,
                     link_factory=lambda c, s: link) as srv:
        page = new_page(chromium, 1280, 900, errors)
        page.goto(srv.url + "/console.html")
        page.fill("#password", PASSWORD)
        page.click("#login-form button[type=submit]")
        page.wait_for_selector("#h-robot[data-v]")  # telemetry flowing: logged in, page set up
        running_trial(srv.url, PASSWORD, dict(code="P01", age=30, gender="female", experience="none", trust=4,
                                              consent=True))
        wait_until(lambda: any(v != 0.0 for t, v, _ in link.commands() if t > time.monotonic() - 0.2), 30,
                   "the robot to drive")
        unstuck = threading.Event()
        srv.app.state.event_loop.call_soon_threadsafe(lambda: (time.sleep(4.0), unstuck.set()))
        time.sleep(0.2)
        t0 = time.monotonic()
        page.click("#estop")  # a real mouse press and release
        wait_until(lambda: zero_run_start(link.commands(), t0) is not None, 30, "the robot zeroed")
        zeroed = zero_run_start(link.commands(), t0) - t0
        # The answer's line (saved or not: a loaded machine may take longer than the 0.1 s the
        # answer waits for the store), not the line of a request that failed.
        page.wait_for_function("() => { const t = document.getElementById('global-status').textContent;"
                               " return t.startsWith('E-STOP') && !t.includes('failed'); }")
        answered_while_stuck = not unstuck.is_set()
        page.close()
    print(f"\nconsole E-STOP with the main server stuck: zero {zeroed * 1e3:.0f} ms after the click")
    assert answered_while_stuck, "the page's answer came from the main server after all"
    assert zeroed < 1.0  # a click's own time in chromium included; the main route would take 4 s
    assert not errors, errors
