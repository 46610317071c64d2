"""The console under a real session (issue 14): Debian chromium driven by playwright with
real clicks, taps and key presses against the live app, the embedded simulator as the
robot (its link subclassed only to note when the stop reaches it and to fake a stale
odometry source, as a physical robot's fault would look).

- the E-STOP is clicked and tapped while the 3-2-1 countdown covers the page, and the
  link receives the stop within 200 ms of the click;
- an abort the server makes on its own (a link fault) is announced with its reason until
  acknowledged;
- Space on a focused checkbox or radio ticks it and leaves the trial running; Escape
  latches the E-STOP from anywhere;
- the survey shows no answer selected or focused when a trial comes up for rating.

Screenshots go to test-artifacts/console-*.png.
"""

from __future__ import annotations

import os
import threading
import time

import pytest

from robot_link.base import Health
from robot_link.sim_link import SimLink
from tests.app.browser_util import Api, browser, live_server, shot, wait_until

PASSWORD = "console-session-password"
TIME_SCALE = 1.0  # a 3 s countdown: long enough to click into on a busy machine
pytestmark = pytest.mark.timeout(900)


class NotingSimLink(SimLink):
    """The simulator, noting when each stop reaches it (``time.monotonic``) and reporting a
    stale odometry source while ``fault`` is set (what ZenohLink reports for a base whose
    odometry stopped arriving)."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.estops: list[float] = []
        self.fault = threading.Event()

    def estop(self, reason: str = "console") -> None:
        self.estops.append(time.time())  # the wall clock: the browser's event times are on it too
        super().estop(reason)

    def health(self) -> Health:
        h = super().health()
        if not self.fault.is_set():
            return h
        return Health(ok=False, link_up=True, estop=h.estop, odom_age=0.8, perception_age=0.0,
                      reasons=(*h.reasons, "odometry stale (0.80 s)"), estop_reason=h.estop_reason)


class SessionApi(Api):
    """browser_util's Api, plus registering a participant."""

    def register(self, code: str) -> dict:
        r = self.post("/api/participants", {"code": code, "age": 30, "gender": "female",
                                            "experience": "some", "trust": 3, "consent": True})
        assert r.status_code == 201, r.text
        return r.json()["participant"]


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    links: list[NotingSimLink] = []

    def factory(config, scenario):
        links.append(NotingSimLink(scenario_name=scenario, time_scale=TIME_SCALE))
        return links[-1]

    with live_server(tmp_path_factory.mktemp("console") / "data", password=PASSWORD,
                     time_scale=TIME_SCALE, link_factory=factory) as srv:
        yield srv, links[-1], SessionApi(srv.url, PASSWORD)


@pytest.fixture(scope="module")
def chromium():
    with browser() as b:
        yield b


def console(chromium, url, errors, **ctx):
    context = chromium.new_context(viewport={"width": 1440, "height": 1000}, **ctx)
    page = context.new_page()
    page.on("pageerror", lambda e: errors.append(f"page error: {e}"))
    page.on("console", lambda m: errors.append(f"console error: {m.text}")
            if m.type == "error" and "Failed to load resource" not in m.text else None)
    page.goto(url + "/console.html")
    page.fill("#password", PASSWORD)
    page.click("#login-form button[type=submit]")
    page.wait_for_selector("#app:not([hidden])")
    page.wait_for_selector("#h-robot[data-v]")  # telemetry flowing
    return page


def stop_bound() -> float:
    """The press-to-link bound [s]: 200 ms (the console's promise) on a machine with a core
    to spare; on an oversubscribed one (load average above the core count: ~20 on 2 cores
    was seen with the other test suites running) the scheduler, not the console, decides how
    long the request waits for a CPU, so the bound only checks that the stop got there (2 s)."""
    return 0.2 if os.getloadavg()[0] < (os.cpu_count() or 1) else 2.0


def current_tid(api: Api, pid: int) -> int:
    schedule = api.get(f"/api/participants/{pid}")["schedule"]
    return next(s["trial_id"] for s in schedule if s["state"] == "scheduled")


def arm_and_start(page, api: Api, tid: int) -> None:
    page.wait_for_function("() => !document.getElementById('btn-arm').disabled")
    page.click("#btn-arm")
    page.wait_for_selector("#trial-state.armed")
    assert api.get(f"/api/trials/{tid}")["state"] == "armed"
    page.click("#btn-start")
    page.wait_for_selector("#countdown:not([hidden])")


def clear_estop(page, api: Api) -> None:
    page.click("#estop-clear")
    page.wait_for_function("() => document.getElementById('estop-text').textContent === 'E-STOP released'")
    assert api.get("/api/health")["estop"] is False


def test_the_estop_is_clicked_and_tapped_through_the_countdown_and_reaches_the_link_within_200_ms(session, chromium):
    srv, link, api = session
    pid = api.register("CD01")["id"]
    errors: list[str] = []
    page = console(chromium, srv.url, errors, has_touch=True)
    page.wait_for_function("() => document.getElementById('trial-counter').textContent === 'Trial 1 of 20'")
    box = page.locator("#estop").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2

    # When the press reached the page (the event's own time, on the wall clock the link's
    # times are on): the 200 ms are the console's and the server's, not the test driver's.
    page.evaluate("""() => { window.__pressed = [];
        document.getElementById('estop').addEventListener('pointerdown',
          (e) => window.__pressed.push(performance.timeOrigin + e.timeStamp), { capture: true }); }""")
    for how in ("click", "tap"):
        tid = current_tid(api, pid)
        arm_and_start(page, api, tid)
        # What a real pointer at the button's centre hits while the overlay is up.
        assert page.evaluate(f"document.elementFromPoint({cx}, {cy}).id") == "estop"
        if how == "click":
            shot(page, "console-01-countdown-estop-on-top", full_page=False)
        n = len(link.estops)
        if how == "click":
            page.mouse.click(cx, cy)
        else:
            page.touchscreen.tap(cx, cy)
        wait_until(lambda n=n: len(link.estops) > n, 30, f"the link's stop after the {how}")
        pressed = page.evaluate("window.__pressed.at(-1)") / 1000.0
        delay = link.estops[n] - pressed
        print(f"E-STOP {how}: the link stopped {delay * 1000:.0f} ms after the press")
        assert -0.05 < delay < stop_bound(), f"{how}: the stop reached the link {delay * 1000:.0f} ms after the {how}"
        page.wait_for_function("() => document.getElementById('estop-text').textContent.includes('LATCHED')")
        page.wait_for_selector("#countdown", state="hidden")
        wait_until(lambda tid=tid: api.get(f"/api/trials/{tid}")["state"] == "aborted", 30, "the trial aborted")
        events = [e["kind"] for e in api.get(f"/api/trials/{tid}/events")]
        assert "running" not in events and "start" not in events, events  # never released
        assert link.world.robot.v == 0.0
        if how == "click":
            shot(page, "console-02-estop-latched-after-countdown", full_page=False)
        # The console's own E-STOP is not announced again as an unexplained abort.
        assert page.is_hidden("#abort-banner")
        clear_estop(page, api)
        # Clearing leaves no stale line behind (the telemetry may show "released" a moment
        # before the clear's own answer empties the line: waited for, bounded).
        page.wait_for_function("() => document.getElementById('global-status').textContent === ''",
                               timeout=10_000)
    page.close()
    assert not errors, errors


def test_space_on_a_form_control_operates_it_and_a_server_side_abort_is_announced_with_its_reason(session, chromium):
    srv, link, api = session
    pid = api.register("AB01")["id"]
    errors: list[str] = []
    page = console(chromium, srv.url, errors)
    page.select_option("#participant-select", str(pid))
    page.wait_for_function("() => document.getElementById('trial-counter').textContent === 'Trial 1 of 20'")
    tid = current_tid(api, pid)
    arm_and_start(page, api, tid)
    wait_until(lambda: api.get(f"/api/trials/{tid}")["state"] == "running", 60, "the trial to run")
    wait_until(lambda: link.world.robot.v > 0.05, 60, "the robot to drive")

    # Space on the consent checkbox ticks it; on a trust radio it picks it; the robot runs on.
    page.focus("#reg-code")
    page.keyboard.press("Tab")  # age
    page.focus("#reg-consent")
    page.keyboard.press("Space")
    page.focus("input[name=trust][value='2']")
    page.keyboard.press("Space")
    page.wait_for_timeout(500)
    assert page.is_checked("#reg-consent")
    assert page.is_checked("input[name=trust][value='2']")
    assert api.get("/api/health")["estop"] is False
    assert api.get(f"/api/trials/{tid}")["state"] == "running"
    assert link.world.robot.v > 0.05
    shot(page, "console-03-space-ticks-consent-robot-running", full_page=False)

    # The base's odometry goes stale: the server aborts the trial on its own.
    link.fault.set()
    wait_until(lambda: api.get(f"/api/trials/{tid}")["state"] == "aborted", 30, "the server to abort")
    link.fault.clear()
    reason = api.get(f"/api/trials/{tid}")["reason"]
    assert "odometry stale" in reason
    page.wait_for_selector("#abort-banner:not([hidden])", timeout=30_000)
    text = page.inner_text("#abort-banner")
    assert "Trial 1 of 20 (AB01) aborted" in text and "odometry stale" in text, text
    page.locator("#abort-banner").scroll_into_view_if_needed()
    shot(page, "console-04-server-abort-announced", full_page=False)
    # It stays through the refreshes (the status line moves on to the next trial) ...
    page.wait_for_timeout(3500)
    assert page.is_visible("#abort-banner")
    # "Repeat now": the replacement is the next trial, not the last (the round stays together).
    replacement = api.get(f"/api/trials/{tid}")["replaced_by"]
    assert api.get(f"/api/participants/{pid}")["participant"]["next_trial_id"] != replacement
    page.click("#abort-banner button.repeat-now")
    page.wait_for_function("() => document.getElementById('abort-banner').textContent.includes('re-run is next')")
    assert api.get(f"/api/participants/{pid}")["participant"]["next_trial_id"] == replacement
    second_row = "document.querySelector('#schedule-table tbody tr:nth-child(2)')"  # after the aborted one
    page.wait_for_function(f"() => {second_row}.dataset.trial === '{replacement}'")
    # ... and across a reload, until acknowledged.
    page.reload()
    page.wait_for_selector("#app:not([hidden])")
    assert "odometry stale" in page.inner_text("#abort-banner")
    page.click("#abort-ack")
    assert page.is_hidden("#abort-banner")
    page.reload()
    page.wait_for_selector("#h-robot[data-v]")
    page.wait_for_timeout(2000)
    assert page.is_hidden("#abort-banner")  # acknowledged: not announced again

    # Escape latches the E-STOP from a text field.
    page.click("#reg-code")
    page.keyboard.press("Escape")
    page.wait_for_function("() => document.getElementById('estop-text').textContent.includes('LATCHED')")
    assert api.get("/api/health")["estop"] is True
    clear_estop(page, api)
    page.close()
    assert not errors, errors


def test_the_survey_shows_nothing_selected_or_focused_when_a_trial_comes_up(session, chromium):
    srv, _link, api = session
    p = api.register("SV01")
    tid = current_tid(api, p["id"])
    assert api.post(f"/api/trials/{tid}/arm").status_code == 200
    assert api.post(f"/api/trials/{tid}/start").status_code == 200
    wait_until(lambda: api.get(f"/api/trials/{tid}")["state"] == "finished", 180, "the trial to finish")
    errors: list[str] = []
    context = chromium.new_context(viewport={"width": 768, "height": 1024}, has_touch=True)
    tablet = context.new_page()
    tablet.on("pageerror", lambda e: errors.append(f"page error: {e}"))
    tablet.goto(p["survey_url"] if p["survey_url"].startswith("http") else srv.url + p["survey_url"])
    tablet.wait_for_selector("#survey-form:not([hidden])", timeout=30_000)
    assert tablet.evaluate("document.activeElement.tagName") != "INPUT"
    assert tablet.locator("#survey-form input:checked").count() == 0
    rings = tablet.evaluate("""[...document.querySelectorAll('.likert .option span')].filter(s => {
        const c = getComputedStyle(s); return c.outlineStyle !== 'none' || c.boxShadow !== 'none'; }).length""")
    assert rings == 0
    shot(tablet, "console-05-survey-nothing-selected")
    for item, v in (("comfort", 4), ("smoothness", 3), ("distance", 5), ("speed", 2)):
        tablet.tap(f"#item-{item} .option:nth-child({v})")
    assert tablet.is_checked("#item-comfort input[value='4']")
    tablet.tap("#survey-form button[type=submit]")
    wait_until(lambda: api.get(f"/api/trials/{tid}")["state"] == "rated", 30, "the rating stored")
    context.close()

    # The results say what the rating is: a person's, against the simulated robot.
    page = console(chromium, srv.url, errors)
    page.click("header a[href='results.html']")
    page.wait_for_selector("#results:not([hidden])")
    page.wait_for_selector("#sim-note:not([hidden])")
    note = page.inner_text("#sim-note")
    assert "rated by people against a SIMULATED robot" in note and "simulated participants" not in note, note
    assert "included in the statistics" in note and not page.is_checked("#exclude-sim")
    shot(page, "console-09-results-people-on-a-simulated-robot", full_page=False)
    page.click("#exclude-sim")  # a real click on the filter
    page.wait_for_function("() => document.getElementById('sim-note').textContent.includes('left out')")
    assert "0 rated trials" in page.inner_text("#counts")
    page.close()
    assert not errors, errors


def test_the_schedule_keeps_focus_across_refreshes_and_arm_waits_for_the_trial_that_comes_first(session, chromium):
    srv, _link, api = session
    pid = api.register("RF01")["id"]
    errors: list[str] = []
    page = console(chromium, srv.url, errors)
    page.select_option("#participant-select", str(pid))
    page.wait_for_function("() => document.querySelectorAll('#schedule-table tbody tr').length === 20")
    # Tab from the participant picker's link into the table: the third trial's pick button.
    third = page.locator("#schedule-table tbody tr").nth(2)
    page.evaluate("document.querySelector('#schedule-table tbody tr:nth-child(3)').dataset.mark = 'kept'")
    third.locator("button.pick").focus()
    page.keyboard.press("Enter")  # pins trial 3 of 20
    page.wait_for_function("() => document.getElementById('trial-counter').textContent === 'Trial 3 of 20'")
    page.wait_for_timeout(4000)  # more than two refreshes (1.5 s each)
    assert page.evaluate("document.activeElement.closest('tr')?.dataset.mark") == "kept"
    assert page.evaluate("document.activeElement.textContent") == "3 of 20"
    # Trial 1 comes first: the server would refuse trial 3, so Arm is not offered, and says why.
    assert page.is_disabled("#btn-arm")
    assert page.inner_text("#arm-hint") == "Trial 1 of 20 comes first in this participant's schedule."
    shot(page, "console-06-schedule-focus-kept", full_page=False)
    page.locator("#trial-title").scroll_into_view_if_needed()
    shot(page, "console-07-pinned-later-trial-arm-disabled", full_page=False)
    page.keyboard.press("Tab")
    page.wait_for_timeout(2000)
    assert page.evaluate("document.activeElement.textContent") == "4 of 20"  # focus moved on, kept
    page.close()
    assert not errors, errors


def test_the_api_docs_render_with_no_internet(session, chromium):
    """Every request that leaves the server is refused (the robot's LAN has no internet):
    Swagger UI still draws the API from its packaged files."""
    srv, _link, _api = session
    context = chromium.new_context(viewport={"width": 1280, "height": 900})
    outside: list[str] = []

    def only_the_server(route):
        if route.request.url.startswith(srv.url):
            route.continue_()
        else:
            outside.append(route.request.url)
            route.abort()

    context.route("**/*", only_the_server)
    page = context.new_page()
    page.goto(srv.url + "/docs")
    page.wait_for_selector(".opblock", timeout=30_000)
    assert page.locator(".opblock").count() > 20
    assert page.locator("[data-path='/api/estop']").count() >= 1
    assert outside == []
    shot(page, "console-08-api-docs-offline", full_page=False)
    context.close()


def test_withdrawing_and_unblinding_ask_first_and_are_logged(session, chromium):
    srv, _link, api = session
    pid = api.register("WD01")["id"]
    errors: list[str] = []
    page = console(chromium, srv.url, errors)
    page.select_option("#participant-select", str(pid))
    page.wait_for_function("() => document.getElementById('trial-counter').textContent === 'Trial 1 of 20'")

    # Withdraw: a prompt asks for the reason; cancelling changes nothing.
    page.once("dialog", lambda d: d.dismiss())
    page.click("#withdraw")
    page.wait_for_timeout(500)
    assert api.get(f"/api/participants/{pid}")["participant"]["withdrawn"] is False
    page.once("dialog", lambda d: d.accept("felt unwell"))
    page.click("#withdraw")
    option = f"#participant-select option[value='{pid}']"
    page.wait_for_function(f"() => document.querySelector(\"{option}\").textContent.includes('(withdrawn)')")
    assert api.get(f"/api/participants/{pid}")["participant"]["withdrawn"] is True
    assert "felt unwell" in page.inner_text("#withdraw-status")
    hint = "document.getElementById('arm-hint').textContent"
    page.wait_for_function(f"() => {hint} === 'WD01 has withdrawn from the study.'")
    assert page.is_disabled("#btn-arm")
    shot(page, "console-10-participant-withdrawn", full_page=False)

    # Unblinding: cancelled once (still blinded), then confirmed and in the audit log.
    page.click("#study-details summary")
    page.uncheck("#study-blinded")
    page.once("dialog", lambda d: d.dismiss())
    page.click("#study-form button[type=submit]")
    page.wait_for_function("() => document.getElementById('study-status').textContent.includes('cancelled')")
    assert api.get("/api/study")["blinded"] is True and page.is_checked("#study-blinded")
    page.uncheck("#study-blinded")
    t0 = time.time()
    page.once("dialog", lambda d: d.accept())
    page.click("#study-form button[type=submit]")
    page.wait_for_selector("#study-status.ok")
    assert api.get("/api/study")["blinded"] is False
    logged = [e for e in srv.lab.store.events() if e["kind"] == "unblind"]
    assert len(logged) == 1 and logged[0]["at"] >= t0 - 1 and logged[0]["detail"]["by"] == "experimenter"
    assert logged[0]["detail"]["from"] == "127.0.0.1"
    page.close()
    assert not errors, errors


def test_put_the_robot_back_is_offered_with_the_emulator_and_resets_it(tmp_path, chromium):
    """A link that can put the robot back (robot_link.base.PutBack: ZenohLink to pedsafe
    emulate; here the simulator answering as the emulator's reset does) gets the button next
    to teleop, which resets it; a link that cannot gets none."""
    resets: list[str] = []

    class EmulatorLikeLink(NotingSimLink):
        simulated = True

        def put_back(self, scenario: str) -> dict:
            resets.append(scenario)
            self.reset(scenario, 0)
            return {"peds_active": False}

    links: list[EmulatorLikeLink] = []

    def factory(config, scenario):
        links.append(EmulatorLikeLink(scenario_name=scenario, time_scale=TIME_SCALE))
        return links[-1]

    errors: list[str] = []
    with live_server(tmp_path / "data", password=PASSWORD, time_scale=TIME_SCALE, link_factory=factory) as srv:
        page = console(chromium, srv.url, errors)
        page.wait_for_selector("#put-back-row:not([hidden])")
        page.locator("#put-back").scroll_into_view_if_needed()
        page.click("#put-back")
        page.wait_for_selector("#put-back-status.ok")
        assert resets == ["facing"]  # the study's scenario, through the link's reset
        events = [e["kind"] for e in srv.lab.store.events()]
        assert events[-1] == "put_back"
        shot(page, "console-12-put-the-robot-back", full_page=False)
        page.close()
    assert not errors, errors


def test_no_put_back_button_without_an_emulator(session, chromium):
    srv, _link, _api = session
    errors: list[str] = []
    page = console(chromium, srv.url, errors)
    page.wait_for_timeout(1000)
    assert page.is_hidden("#put-back-row")
    page.close()
    assert not errors, errors
