"""The viser view: lifecycle, what it draws, the navigator controls, replay."""

from __future__ import annotations

import socket
import threading
import time

import httpx
import numpy as np
import pytest

from app.recording.reader import read_recording
from app.recording.writer import TrialRecorder
from app.view.demo import DemoWorld
from app.view.gui import SLIDERS
from app.view.scene import frame_from_tick
from app.view.viser_view import ViserView
from nav_core.field import force_field
from nav_core.params import Params, Variant, params_for
from tests.app.apptest_support import free_port


def wait_for(cond, timeout=15.0, what="condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture
def view():
    v = ViserView("127.0.0.1", free_port(), variant=Variant.SFM, params=params_for(Variant.SFM))
    v.start()
    yield v
    v.stop()


def run_trial(view, world, n=60, trial_id=1, blinded=False, end=True):
    world.trial_id = trial_id
    world.reset()
    view.on_trial_start(world.info(blinded=blinded))
    ticks = [world.tick(trial_id=trial_id) for _ in range(n)]
    for t in ticks:
        view.on_tick(t)
    if end:
        wait_for(lambda: view._latest is ticks[-1] and view._latest_frame_src is ticks[-1],
                 what="the last tick drawn")
        view.on_trial_end(world.info(blinded=blinded), "finished", None)
    return ticks


def test_starts_serves_its_page_and_stops_cleanly():
    port = free_port()
    v = ViserView("127.0.0.1", port).start()
    assert v.port == port and v.url == f"http://127.0.0.1:{port}/"
    r = httpx.get(v.url, timeout=10)
    assert r.status_code == 200 and "text/html" in r.headers["content-type"]
    assert "<html" in r.text.lower()
    v.stop()
    assert v.server is None
    assert not any(t.name == "pedsafe-view" for t in threading.enumerate())
    with pytest.raises(httpx.ConnectError):
        httpx.get(f"http://127.0.0.1:{port}/", timeout=2)
    with pytest.raises(RuntimeError):
        _ = v.port


def test_busy_port_is_reported_through_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        busy = s.getsockname()[1]
        v = ViserView("127.0.0.1", busy).start()
        try:
            assert v.port != busy  # viser silently moves on: read it back
            assert httpx.get(v.url, timeout=10).status_code == 200
        finally:
            v.stop()


def test_draws_the_robot_and_the_field_nav_core_computes(view):
    world = DemoWorld(Variant.TSFM)
    view.set_nav_source(world.nav)
    ticks = run_trial(view, world, n=80, end=False)
    wait_for(lambda: view.fields_computed > 0 and view._latest_frame_src is ticks[-1]
             and view.drawer._last is view._latest_frame, what="a field drawn for the last tick")
    time.sleep(1.2 / view.field_hz)  # let the field catch up with the last frame
    wait_for(lambda: view.drawer._last is view._latest_frame, what="last frame drawn")
    frame = view.drawer._last
    d = view.drawer
    assert tuple(d.robot.position[:2]) == pytest.approx((frame.x, frame.y))
    # The field arrows start on the grid and point along nav_core's field there.
    pts = np.asarray(d._field_handle.points, dtype=float)
    np.testing.assert_allclose(pts[:, 0, :2], d._grid, atol=1e-5)
    expected = force_field(d._grid, frame.robot.velocity, frame.ped_pos, frame.ped_vel,
                           frame.walls, world.params, Variant.TSFM)
    drawn = pts[:, 1, :2] - pts[:, 0, :2]
    strong = np.linalg.norm(expected, axis=1) > 1.0
    assert strong.sum() > 10
    cos = np.sum(drawn[strong] * expected[strong], axis=1) / (
        np.linalg.norm(drawn[strong], axis=1) * np.linalg.norm(expected[strong], axis=1))
    assert cos.min() > 0.999
    # One force arrow per pedestrian and per wall.
    assert np.asarray(d.forces["social"].points).shape[0] == len(frame.ped_pos)
    assert np.asarray(d.forces["boundary"].points).shape[0] == len(frame.walls)
    assert d.forces["total"].visible


def test_slider_change_calls_the_params_callback(view):
    calls = []
    view.set_variant_control(lambda variant, params: calls.append((variant, params)) or True)
    view.gui.handles.nav.sliders["alpha"].value = 250.0
    assert calls and calls[-1][0] == Variant.SFM and calls[-1][1].alpha == 250.0
    assert view.params.alpha == 250.0
    view.gui.handles.nav.variant.value = "PTSFM"
    assert calls[-1][0] == Variant.PTSFM and calls[-1][1].alpha == 250.0
    assert view.variant == Variant.PTSFM
    assert [e["accepted"] for e in view.param_log] == [True, True]
    assert view.param_log[0]["params"]["alpha"] == 250.0


@pytest.mark.parametrize("refuse", ["false", "raise"])
def test_refused_change_reverts_the_slider(view, refuse):
    def callback(variant, params):
        if refuse == "raise":
            raise RuntimeError("a study trial is running")
        return False

    view.set_variant_control(callback)
    before = view.params
    view.gui.handles.nav.sliders["beta"].value = 3.3
    assert view.gui.handles.nav.sliders["beta"].value == pytest.approx(before.beta)
    assert view.params == before
    entry = view.param_log[-1]
    assert entry["accepted"] is False and entry["params"]["beta"] == 3.3
    if refuse == "raise":
        assert "study trial" in entry["reason"]
    assert "refused" in view.gui.handles.nav.status.content


def test_controls_lock_during_a_trial_and_changes_are_refused(view):
    calls = []
    view.set_variant_control(lambda v, p: calls.append(p) or True)
    world = DemoWorld(Variant.SFM)
    run_trial(view, world, n=20, end=False)
    # (the view locks them one by one, from its own thread)
    nav = view.gui.handles.nav
    wait_for(lambda: all(nav.sliders[n].disabled for n in SLIDERS) and nav.variant.disabled,
             what="controls locked")
    old = view.params.alpha
    assert view.request_change(Variant.SFM, view.params.replace(alpha=10.0)) is False
    assert calls == [] and view.params.alpha == old
    assert view.gui.handles.nav.sliders["alpha"].value == pytest.approx(old)
    view.on_trial_end(world.info(), "aborted", "test")
    wait_for(lambda: not view.gui.handles.nav.sliders["alpha"].disabled, what="controls unlocked")
    assert view.request_change(Variant.SFM, view.params.replace(alpha=10.0)) is True
    assert calls[-1].alpha == 10.0


def test_blinded_trial_hides_the_variant_but_draws_the_field(view):
    world = DemoWorld(Variant.PTSFM)
    view.set_nav_source(world.nav)  # the server knows what the navigator runs
    run_trial(view, world, n=40, blinded=True, end=False)
    wait_for(lambda: "Trial 1" in view.gui.handles.status.content, what="status")
    wait_for(lambda: view.fields_computed > 0, what="field")
    text = view.gui.handles.status.content
    assert "hidden" in text and "PTSFM" not in text
    assert view.drawer._field_handle is not None and view.drawer._field_handle.visible


def test_replay_of_the_last_trial_with_the_scrubber(view):
    world = DemoWorld(Variant.SFM)
    ticks = run_trial(view, world, n=100, trial_id=5)
    wait_for(lambda: 5 in view._finished, what="trial kept for replay")
    assert view.load_replay(5)
    g = view.gui.handles.replay
    assert g.scrub.max == pytest.approx(ticks[-1].t - ticks[0].t)
    assert not g.scrub.disabled
    g.scrub.value = 1.0
    target = frame_from_tick(ticks[50])  # t = 1.0 s
    wait_for(lambda: view.drawer._last is not None and view.drawer._last.t == pytest.approx(1.0),
             what="scrubbed frame drawn")
    assert tuple(view.drawer.robot.position[:2]) == pytest.approx((target.x, target.y))
    # The replay's path runs from the start to the scrubbed instant.
    path = np.asarray(view.drawer.path.points)
    assert path.shape[0] == 50  # 51 poses up to t = 1.0 s → 50 segments
    np.testing.assert_allclose(path[-1, 1, :2], (target.x, target.y), atol=1e-5)
    np.testing.assert_allclose(path[0, 0, :2], (ticks[0].obs.robot.x, ticks[0].obs.robot.y),
                               atol=1e-5)
    # "Follow robot" keeps the robot at the view's origin.
    assert tuple(view.drawer.root.position[:2]) == pytest.approx((-target.x, -target.y))
    assert "Replaying trial 5" in g.status.content
    view.leave_replay()
    assert view._replay is None
    assert view.load_replay(99) is False  # unknown and no loader


def test_replay_loads_a_recording_through_the_loader(tmp_path, view):
    world = DemoWorld(Variant.PSFM)
    world.trial_id = 12
    rec = TrialRecorder(tmp_path, batch_s=0.05).start()
    rec.on_trial_start(world.info())
    ticks = [world.tick(trial_id=12) for _ in range(50)]
    for t in ticks:
        rec.on_tick(t)
    rec.on_trial_end(world.info(), "finished", None)
    rec.stop()
    view.set_replay_loader(lambda tid: read_recording(rec.path_for(tid)))
    assert view.load_replay(12)
    assert view._replay.variant == Variant.PSFM and len(view._replay.frames) == 50
    view.gui.handles.replay.scrub.value = 0.5
    wait_for(lambda: view.drawer._last is not None and view.drawer._last.t == pytest.approx(0.5),
             what="recorded frame drawn")
    wait_for(lambda: view.drawer._field_handle is not None and view.drawer._field_handle.visible,
             what="field of the recorded frame")
    # A loader that fails is reported, not raised.
    view.set_replay_loader(lambda tid: read_recording(tmp_path / "missing.rrd"))
    assert view.load_replay(13) is False
    assert "No saved time series" in view.gui.handles.replay.status.content


def test_layer_toggle_hides_the_group(view):
    view.gui.handles.layers["field"].value = False
    assert view.drawer.groups["field"].visible is False
    view.gui.handles.layers["field"].value = True
    assert view.drawer.groups["field"].visible is True


def test_sink_methods_work_before_start():
    v = ViserView("127.0.0.1", free_port())
    world = DemoWorld()
    v.on_trial_start(world.info())
    v.on_tick(world.tick(trial_id=0))
    v.on_trial_end(world.info(), "finished", None)
    assert v.ticks_seen == 1
    v.stop()  # never started: a no-op


def test_bad_rates():
    with pytest.raises(ValueError, match="rate_hz"):
        ViserView(rate_hz=0)
    assert isinstance(Params(), Params)


def test_replay_from_a_saved_series_file(tmp_path, view):
    """The trial console's .npz series (app.store.series) as a replay source."""
    from app.store.series import build_arrays, load_series, save_series
    from app.view.scene import series_from_arrays

    world = DemoWorld(Variant.TSFM)
    world.trial_id = 21
    ticks = [world.tick(trial_id=21) for _ in range(60)]
    path = save_series(tmp_path / "21.npz", build_arrays(world.info(), ticks))
    series = series_from_arrays(load_series(path))
    assert series.trial_id == 21 and series.variant == Variant.TSFM
    assert series.params == world.params and len(series.frames) == 60
    f, t = series.frames[30], ticks[30]
    assert (f.x, f.y, f.theta) == pytest.approx((t.obs.robot.x, t.obs.robot.y, t.obs.robot.theta))
    np.testing.assert_allclose(f.force, t.nav.force)
    np.testing.assert_allclose(f.ped_pos, t.obs.ped_pos)
    view.set_replay_loader(lambda tid: series_from_arrays(load_series(tmp_path / f"{tid}.npz")))
    assert view.load_replay(21)
    view.gui.handles.replay.scrub.value = 0.6
    wait_for(lambda: view.drawer._last is not None and view.drawer._last.t == pytest.approx(0.6),
             what="series frame drawn")
    assert view.drawer.forces["total"].visible and not view.drawer.forces["social"].visible
    # Blinded: the series has no variant, so the replay draws no field.
    blinded = series_from_arrays(load_series(save_series(
        tmp_path / "22.npz", build_arrays(world.info(blinded=True), ticks))))
    assert blinded.variant is None and blinded.params is None


@pytest.mark.parametrize("blinded", [True, False])
def test_armed_trial_of_a_blinded_study_does_not_name_the_variant(blinded):
    # Armed / counting down: the navigator is known (nav_source) but the trial's own
    # info, which carries the blinding, has not arrived yet.
    world = DemoWorld(Variant.PTSFM)
    view = ViserView("127.0.0.1", free_port(), nav_source=world.nav, blinded=lambda: blinded)
    view.start()
    try:
        world.reset()
        for _ in range(20):
            view.on_tick(world.tick(trial_id=None))
        wait_for(lambda: "navigator" in view.gui.handles.status.content, what="status")
        text = view.gui.handles.status.content
        assert ("PTSFM" not in text and "hidden" in text) if blinded else "PTSFM" in text
    finally:
        view.stop()


def test_the_blinded_view_hides_what_tells_the_variants_apart_while_the_study_is_blinded():
    """``blind_view`` (serve --view-blinded): while the study is blinded no field is computed
    or shown, the force arrows and predictions are hidden (a layer checkbox cannot bring them
    back), the status names neither the variant nor the field's magnitude; unblinded, the
    layers come back as the checkboxes say."""
    blinded = [True]
    world = DemoWorld(Variant.PTSFM)
    v = ViserView("127.0.0.1", free_port(), nav_source=world.nav, blinded=lambda: blinded[0], blind_view=True)
    v.start()
    try:
        run_trial(v, world, n=40, blinded=True, end=False)
        wait_for(lambda: v.frames_drawn > 0 and "blinded view" in v.gui.handles.status.content, what="a frame")
        assert v.fields_computed == 0
        groups = v.drawer.groups
        assert not groups["field"].visible and not groups["forces"].visible and not groups["predictions"].visible
        assert groups["peds"].visible and groups["path"].visible  # the trial itself stays in view
        v.drawer.set_layer("field", True)  # as the Field checkbox would
        assert not groups["field"].visible
        text = v.gui.handles.status.content
        assert "PTSFM" not in text and "field max" not in text and "hidden" in text
        blinded[0] = False  # unblinded: the field is computed and the layers are back
        wait_for(lambda: v.fields_computed > 0, what="the field after unblinding")
        assert groups["field"].visible and groups["forces"].visible
    finally:
        v.stop()
