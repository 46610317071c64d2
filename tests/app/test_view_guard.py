"""The 3D view's port (issue 20, item 3): a websocket from a foreign Origin changed the
stored SFM α from 183.5 to 400, and a flood of camera messages perturbed the loop.

Each test talks to the real viser server of a running trial server over a real websocket,
as the viser page would (its subprotocol, msgpack messages): first the fault reproduced on
an unguarded view (the message really does change α), then refused by the guard.
"""

from __future__ import annotations

import time

import msgspec
import pytest
import viser
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from tests.app.apptest_support import serve, wait_for

CAMERA = {"type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [0.0, 0.0, 5.0],
          "fov": 1.0, "near": 0.01, "far": 100.0, "image_height": 480, "image_width": 640,
          "look_at": [0.0, 0.0, 0.0], "up_direction": [0.0, 0.0, 1.0]}


def stored_alpha(s) -> float:
    return float(s.lab.store.study()["settings"]["params"]["SFM"]["alpha"])


def open_view(view, origin: str | None, token: str | None = None):
    url = f"ws://127.0.0.1:{view.port}/" + (f"?token={token}" if token else "")
    return connect(url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None, open_timeout=20,
                   additional_headers={"Origin": origin} if origin else None)


def set_alpha(view, origin: str | None, value: float, token: str | None = None) -> None:
    """Connect, show a camera (viser counts a client as connected from its first), move the
    α slider to ``value``, and linger a moment so the server handles it. A socket the guard
    closes may close before or during the sends; that is the refusal, not an error."""
    uuid = view.gui.handles.nav.sliders["alpha"]._impl.uuid
    with open_view(view, origin, token) as ws:
        deadline = time.monotonic() + 1.0
        try:  # a refused socket may already be closed before the sends (the guard is fast)
            ws.send(msgspec.msgpack.encode(CAMERA))
            ws.send(msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": value}}))
            while time.monotonic() < deadline:
                ws.recv(timeout=0.2)
        except (TimeoutError, ConnectionClosed):
            pass


@pytest.fixture
def unguarded(tmp_path, monkeypatch):
    """The server with its view's guard switched off: how it was before the fix."""
    import app.view.viser_view as vv

    real = vv.ViserView.__init__

    def init(self, *a, guard=None, **kw):
        real(self, *a, **kw)

    monkeypatch.setattr(vv.ViserView, "__init__", init)
    with serve(tmp_path, view=True, view_port=0) as s:
        yield s


def test_unguarded_a_foreign_origin_changes_the_stored_alpha(unguarded):
    s = unguarded
    assert stored_alpha(s) == 183.5
    set_alpha(s.c.app.state.view, "http://evil.example", 400.0)
    wait_for(lambda: stored_alpha(s) == 400.0, 10, "the foreign edit to land (the fault, reproduced)")


def test_a_foreign_origin_is_refused_and_cannot_change_alpha(tmp_path):
    with serve(tmp_path, view=True, view_port=0) as s:
        view = s.c.app.state.view
        with open_view(view, "http://evil.example") as ws:
            with pytest.raises(ConnectionClosed) as closed:
                for _ in range(100):
                    ws.recv(timeout=30)
            assert closed.value.rcvd.code == 1008 and "Origin" in closed.value.rcvd.reason
        set_alpha(view, "http://evil.example", 400.0, token=s.token)  # even with the token
        time.sleep(0.3)
        assert stored_alpha(s) == 183.5
        assert view.guard.stats.refused_origins >= 2


def test_without_the_experimenters_token_the_view_is_read_only(tmp_path):
    with serve(tmp_path, view=True, view_port=0) as s:
        view = s.c.app.state.view
        port = view.port
        set_alpha(view, f"http://127.0.0.1:{port}", 400.0)  # the view's own page, no token
        set_alpha(view, None, 401.0, token="forged-token")  # a script, a wrong token
        survey = s.register()["participant"]["survey_token"]
        set_alpha(view, None, 402.0, token=survey)  # a participant's token is not the experimenter's
        time.sleep(0.3)
        assert stored_alpha(s) == 183.5
        assert view.guard.stats.refused_edits >= 3
        # The console's edit URL carries the token: its edits land.
        edit_url = s.get("/api/view").json()["edit_url"]
        assert edit_url and "token" in edit_url and s.c.get("/api/view").json()["edit_url"] is None
        set_alpha(view, f"http://127.0.0.1:{port}", 250.0, token=s.token)
        wait_for(lambda: stored_alpha(s) == 250.0, 10, "the experimenter's edit to land")


def test_a_camera_flood_is_cut_to_the_clients_rate_and_then_disconnected(tmp_path):
    with serve(tmp_path, view=True, view_port=0) as s:
        view = s.c.app.state.view
        policy = view.guard.policy
        with open_view(view, f"http://localhost:{view.port}") as ws:
            t0 = time.monotonic()
            with pytest.raises(ConnectionClosed) as closed:
                for _ in range(100_000):
                    ws.send(msgspec.msgpack.encode(CAMERA))
                while True:  # all sent before the close: it comes while they are judged
                    ws.recv(timeout=60)
            elapsed = time.monotonic() - t0
        assert closed.value.rcvd is not None and closed.value.rcvd.code == 1008
        assert "flood" in closed.value.rcvd.reason
        stats = view.guard.stats
        handled = stats.judged - stats.over_rate
        print(f"\ncamera flood closed after {elapsed:.2f} s: {stats.judged} judged, {handled} handled")
        assert stats.closed_floods == 1 and stats.over_rate > policy.flood_drops
        assert handled <= policy.burst + policy.rate_hz * (elapsed + 1.0), handled


def test_a_camera_at_a_fast_screens_frame_rate_stays_connected(tmp_path):
    """A browser dragging the camera on a 144 Hz screen sends 144 messages/s: over the rate
    (the rest are dropped), never near a flood."""
    with serve(tmp_path, view=True, view_port=0) as s:
        view = s.c.app.state.view
        with open_view(view, f"http://localhost:{view.port}") as ws:
            for _ in range(3 * 144):
                ws.send(msgspec.msgpack.encode(CAMERA))
                time.sleep(1 / 144)
            wait_for(lambda: view.guard.stats.judged >= 3 * 144, 60, "all messages judged")
            ws.send(msgspec.msgpack.encode(CAMERA))  # still open
        assert view.guard.stats.closed_floods == 0


def test_the_viser_internals_the_guard_wraps_are_still_there():
    """viser has no public hook (app/view/guard.py): fail loudly if an upgrade moves them."""
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        ws = server._websock_server
        assert callable(ws._handle_incoming_message) and isinstance(ws._live_connections, dict)
        assert callable(ws.on_client_connect) and callable(ws.on_client_disconnect)
    finally:
        server.stop()


def test_the_view_takes_the_origins_the_console_is_served_from_and_no_foreign_one():
    """One list of the server's own names (app/web/guards.py): every Host the console answers
    to by name (--allowed-host included) is an Origin the view accepts; other sites' are not."""
    import socket

    from app.view.guard import ViewPolicy
    from app.web.guards import allowed_host_names, view_origin_hosts

    hosts = view_origin_hosts("127.0.0.1", "127.0.0.1", ("lab-pc.example",))
    assert allowed_host_names("127.0.0.1", ("lab-pc.example",)) <= hosts
    policy = ViewPolicy(authorize=lambda token: False, allowed_hosts=hosts)
    for origin in ("http://lab-pc.example:8000", "http://localhost:8000", "http://127.0.0.1:8000",
                   "http://[::1]:8000", f"http://{socket.gethostname().lower()}:8000"):
        assert policy.origin_ok(origin), origin
    for origin in ("http://evil.example", "http://10.1.2.3:8000", "null"):
        assert not policy.origin_ok(origin), origin
    # On all interfaces, the configured address itself is a name the view takes too.
    assert "192.168.7.20" in view_origin_hosts("0.0.0.0", "192.168.7.20")
