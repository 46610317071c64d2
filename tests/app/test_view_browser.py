"""The viser view in a real browser (Debian chromium via playwright) during a simulated run."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from playwright import sync_api as playwright_api  # noqa: E402

from app.control.ticks import TickRecord, TrialInfo
from app.view.viser_view import ViserView
from nav_core import RobotState, navigate
from nav_core.dynamics import step_pose
from nav_core.params import Variant, params_for
from nav_core.scenarios import hall
from robot_link.base import Health, Observation
from tests.app.apptest_support import free_port

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"
WIDTH = 1400
SCENE = WIDTH - 350  # viser's control panel takes the right-hand ~330 px
HEIGHT = 700


def wait_for(cond, timeout=60.0, what="condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


class SimRun(threading.Thread):
    """A 50 Hz passing trial: the robot runs nav_core.navigate, one pedestrian walks at it."""

    def __init__(self, view: ViserView, variant: Variant, trial_id: int = 1) -> None:
        super().__init__(daemon=True)
        self.view, self.trial_id = view, trial_id
        self.variant, self.params = variant, params_for(variant)
        self.walls = hall(-2.0, 18.0, 3.2)
        self.goal = np.array([15.0, 0.0])
        self.robot = RobotState(0.0, 0.0, 0.0, 0.0, 0.0)
        self.ped, self.ped_v = np.array([[13.0, 0.25]]), np.array([[-1.0, 0.0]])
        self.t = 0.0
        self.running = threading.Event()
        self.running.set()
        self.done = threading.Event()

    def info(self) -> TrialInfo:
        return TrialInfo(self.trial_id, "P01", "B", self.variant.value, self.params.as_dict(), True)

    def run(self) -> None:
        self.view.on_trial_start(self.info())
        dt, next_t = 0.02, time.monotonic()
        while not self.done.is_set() and self.t < 60.0:
            if not self.running.is_set():  # held still for a screenshot
                self.running.wait()
                next_t = time.monotonic()
            r = self.robot
            out = navigate(r, self.ped, self.ped_v, self.walls, self.goal, self.params,
                           self.variant, dt)
            obs = Observation(t=self.t, robot=r, ped_pos=self.ped.copy(), ped_vel=self.ped_v.copy(),
                              ped_ids=np.array([1]), walls=self.walls, goal=self.goal,
                              stamp_odom=self.t, stamp_peds=self.t, stamp_walls=self.t)
            self.view.on_tick(TickRecord(self.t, obs, out, out.v_cmd, out.omega_cmd, "trial",
                                         Health(True, True, False, 0.0, 0.0), 0.001, dt,
                                         self.trial_id))
            x, y, th = step_pose(r.x, r.y, r.theta, out.v_cmd, out.omega_cmd, dt)
            self.robot = RobotState(x, y, th, out.v_cmd, out.omega_cmd)
            self.ped = self.ped + self.ped_v * dt
            self.t += dt
            next_t += dt
            time.sleep(max(0.0, next_t - time.monotonic()))
        self.view.on_trial_end(self.info(), "finished", None)


def settled_screenshot(page, path: Path, tries: int = 12) -> np.ndarray:
    """Screenshot once two captures in a row are identical.

    Headless chromium renders WebGL in software here; a capture taken while the
    canvas is still being redrawn comes out washed out (seen with a plain viser
    box scene too), so the scene is held still and captured once it has settled.
    """
    previous = None
    for _ in range(tries):
        page.screenshot(path=str(path), timeout=180_000)  # software WebGL on a loaded machine: slow
        img = np.asarray(Image.open(path).convert("RGB"))
        if previous is not None and np.array_equal(img, previous):
            return img
        previous = img
        time.sleep(0.7)
    return previous


def colour_pixels(img: np.ndarray, rgb, tol=40) -> int:
    return int((np.abs(img[:, :, :3].astype(int) - np.array(rgb)).max(axis=2) < tol).sum())


@pytest.fixture
def browser():
    with playwright_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


def test_view_in_chromium_during_a_simulated_run(browser):
    ARTIFACTS.mkdir(exist_ok=True)
    calls, refuse = [], threading.Event()

    def on_params_change(variant, params):
        calls.append((variant, params))
        return not refuse.is_set()

    view = ViserView("127.0.0.1", free_port(), on_params_change=on_params_change,
                     variant=Variant.PTSFM, params=params_for(Variant.PTSFM))
    sim = SimRun(view, Variant.PTSFM)
    view.set_nav_source(lambda: (sim.variant, sim.params))
    view.start()
    try:
        # Small: headless chromium renders WebGL in software, at a cost per pixel.
        page = browser.new_page(viewport={"width": WIDTH, "height": HEIGHT})
        page.goto(view.url)
        page.get_by_text("Navigator (simulation)").wait_for(timeout=60_000)
        sim.start()
        wait_for(lambda: sim.t > 4.0 and view.fields_computed > 20, what="4 s of trial")
        # Hold the run still for the capture (see settled_screenshot).
        sim.running.clear()
        page.get_by_text("Trial 1").first.wait_for(timeout=60_000)
        img = settled_screenshot(page, ARTIFACTS / "view_trial.png")
        sim.running.set()
        scene = img[:, :SCENE]  # left of the control panel
        assert colour_pixels(scene, (150, 90, 200)) > 300, "pedestrian cylinder not drawn"
        assert colour_pixels(scene, (90, 90, 90), tol=25) > 150, "robot box not drawn"
        assert colour_pixels(scene, (255, 127, 14), tol=60) > 100, "field arrows not drawn"

        # Controls are locked while the trial runs, in the browser too.
        thumbs = page.locator(".mantine-Slider-thumb")  # α, β, T_cr, β_T, T_h, σ, then replay

        def nav_sliders_disabled():
            return [thumbs.nth(i).get_attribute("aria-disabled") == "true" for i in range(6)]

        wait_for(lambda: all(nav_sliders_disabled()), what="sliders disabled during the trial")
        assert view._trial is not None
        sim.done.set()
        sim.join(10)
        wait_for(lambda: not any(nav_sliders_disabled()), what="sliders enabled after the trial")

        # α slider in the browser → the server's callback gets the new parameters.
        thumbs.nth(0).focus()
        page.keyboard.press("ArrowRight")
        wait_for(lambda: calls, what="params callback")
        variant, params = calls[-1]
        assert variant == Variant.PTSFM and params.alpha == pytest.approx(184.0)
        assert view.params.alpha == pytest.approx(184.0)

        # A refused change puts the slider back where it was, in the browser too.
        refuse.set()
        before = thumbs.nth(1).get_attribute("aria-valuenow")
        thumbs.nth(1).focus()
        page.keyboard.press("ArrowRight")
        wait_for(lambda: len(calls) == 2, what="second callback")
        assert calls[-1][1].beta == pytest.approx(1.95)
        wait_for(lambda: thumbs.nth(1).get_attribute("aria-valuenow") == before,
                 what="slider reverted in the browser")
        assert view.params.beta == pytest.approx(1.9)
        page.get_by_text("refused").first.wait_for(timeout=60_000)

        # Replay the trial that just ended, scrubbed to 3 s.
        page.get_by_role("button", name="Load trial").click()
        wait_for(lambda: view._replay is not None, what="replay loaded")
        view.gui.handles.replay.scrub.value = 3.0
        wait_for(lambda: view.drawer._last is not None and abs(view.drawer._last.t - 3.0) < 0.05,
                 what="replay frame")
        page.get_by_text("Replaying trial 1").first.wait_for(timeout=60_000)
        replay = settled_screenshot(page, ARTIFACTS / "view_replay.png")
        print("\nscene pixels (ped, robot, field):", [colour_pixels(img[:, :SCENE], c, tol=t) for c, t in
              (((150, 90, 200), 40), ((90, 90, 90), 25), ((255, 127, 14), 60))], "replay:",
              [colour_pixels(replay[:, :SCENE], c, tol=t) for c, t in
               (((150, 90, 200), 40), ((90, 90, 90), 25), ((255, 127, 14), 60))])
        assert colour_pixels(replay[:, :SCENE], (90, 90, 90), tol=25) > 150, "robot not drawn"
        assert colour_pixels(replay[:, :SCENE], (255, 127, 14), tol=60) > 100, "no field in replay"
        assert colour_pixels(replay[:, :SCENE], (150, 90, 200)) > 300, "no pedestrian in replay"
    finally:
        sim.done.set()
        sim.running.set()
        view.stop()
