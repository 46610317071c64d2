"""The E-STOP path under the floods of issue 20, on a live server (uvicorn, real sockets),
timed from the robot's side: the zero command as the robot receives it (SimLink's command
call; cmd_vel at a zenoh peer standing in for the robot).

Before the fix one unpaced teleop socket delayed ``POST /api/estop`` by seconds (the handler
never yielded, and its messages queued up), 200 wrong logins filled the worker threads the
E-STOP waited for, and a teleop backlog kept the robot moving for seconds after its sender
stopped. Also here: the teleop socket's session end (logout, expiry) and binary frames.
"""

from __future__ import annotations

import asyncio
import json
import threading
import time
from dataclasses import replace

import httpx
import pytest
from starlette.websockets import WebSocketDisconnect

from tests.app.apptest_support import PASSWORD, PERSON, free_port, serve, wait_for
from tests.app.browser_util import live_server
from tests.app.estop_support import (
    TeleopFlood,
    TimedSimLink,
    ZenohRobot,
    running_trial,
    timed_estop,
    zero_run_start,
)

BOUND = 0.2  # [s] the bound on the E-STOP under a teleop flood
V = 0.5  # [m/s] the flood's teleop speed


def login(base_url: str) -> str:
    r = httpx.post(f"{base_url}/api/login", json={"password": PASSWORD}, timeout=30)
    assert r.status_code == 200, r.text
    return r.json()["token"]


def clear(base_url: str, token: str) -> None:
    r = httpx.post(f"{base_url}/api/estop/clear", headers={"Authorization": f"Bearer {token}"}, timeout=30)
    assert r.status_code == 200, r.text


def moving(commands, since: float) -> bool:
    return any(v == V for t, v, _ in commands() if t > since)


def estops_under_teleop_flood(srv, commands, rounds: int = 3) -> list[tuple[float, float]]:
    """E-STOP ``rounds`` times, each while a fresh unpaced teleop flood drives the robot."""
    token = login(srv.url)
    out = []
    for _ in range(rounds):
        with TeleopFlood(srv.port, token, v=V) as flood:
            t = time.monotonic()
            wait_for(lambda t=t: moving(commands, t), 30, "the teleop flood to drive the robot")
            time.sleep(0.5)  # the flood well under way
            t0 = time.monotonic()
            assert moving(commands, t0 - 0.3), \
                f"not driving just before the E-STOP: {flood.replies[-3:]}, {srv.lab.link.health()}, " \
                f"{[(round(t - t0, 3), v) for t, v, _ in commands()[-5:]]}, {srv.lab.loop.stats.snapshot()}"
            answer, zero, body = timed_estop(srv.url, commands)
            assert body["estop"] is True
            assert flood.sent > 50, flood.sent
        out.append((answer, zero))
        clear(srv.url, token)
    return out


def test_estop_under_a_teleop_flood_zeroes_the_sim_robot_and_answers_within_200_ms(tmp_path):
    link = TimedSimLink("facing", seed=0, time_scale=1.0)
    with live_server(tmp_path / "data", password=PASSWORD, time_scale=1.0,
                     link_factory=lambda c, s: link) as srv:
        times = estops_under_teleop_flood(srv, link.commands)
    print("\nE-STOP under a teleop flood (sim): " +
          ", ".join(f"answer {a * 1e3:.0f} ms / zero {z * 1e3:.0f} ms" for a, z in times))
    for answer, zero in times:
        assert zero < BOUND, f"zero reached the robot {zero * 1e3:.0f} ms after the E-STOP"
        assert answer < BOUND, f"the E-STOP answered after {answer * 1e3:.0f} ms"


def test_estop_under_a_teleop_flood_zeroes_cmd_vel_at_the_zenoh_robot_within_200_ms(tmp_path):
    from robot_link.config import PerceptionSettings
    from robot_link.perception import Perception
    from robot_link.perception.cameras import as_extrinsics
    from robot_link.zenoh.link import ZenohLink

    port = free_port()
    robot = ZenohRobot(port)
    cfg = robot.cfg.with_zenoh(mode="peer", connect=(f"tcp/127.0.0.1:{port}",), listen=(),
                               multicast_scouting=False)
    # Perception in a thread, not the niced child process: its starving on a loaded machine
    # (a stale camera zeroes the command too) is not what is timed here.
    cfg = replace(cfg, perception=PerceptionSettings(process=False))
    link = ZenohLink(cfg, perception=Perception(cameras=tuple(as_extrinsics(c) for c in cfg.cameras)),
                     goal=(8.0, 0.0))
    try:
        wait_for(lambda: link.health().ok, 30, "the zenoh link healthy")
        with live_server(tmp_path / "data", password=PASSWORD, time_scale=1.0,
                         link_factory=lambda c, s: link) as srv:
            times = estops_under_teleop_flood(srv, robot.commands)
    finally:
        link.close()
        robot.close()
    print("\nE-STOP under a teleop flood (zenoh): " +
          ", ".join(f"answer {a * 1e3:.0f} ms / zero {z * 1e3:.0f} ms" for a, z in times))
    for answer, zero in times:
        assert zero < BOUND, f"zero cmd_vel reached the robot {zero * 1e3:.0f} ms after the E-STOP"
        assert answer < BOUND, f"the E-STOP answered after {answer * 1e3:.0f} ms"


def test_a_teleop_backlog_stops_the_robot_one_deadman_after_the_last_send(tmp_path):
    link = TimedSimLink("facing", seed=0, time_scale=1.0)
    with live_server(tmp_path / "data", password=PASSWORD, time_scale=1.0,
                     link_factory=lambda c, s: link) as srv:
        token = login(srv.url)
        deadman = srv.lab.loop._deadman.timeout
        with TeleopFlood(srv.port, token, v=V) as flood:
            wait_for(lambda: moving(link.commands, 0.0), 30, "the flood to drive the robot")
            time.sleep(1.5)  # long enough for a queue to build up behind an unpaced sender
            flood.stop_sending()  # the socket stays open: only the deadman can stop the robot
            time.sleep(0.05)
            last = flood.last_sent
            wait_for(lambda: zero_run_start(link.commands(), last) is not None
                     and time.monotonic() - last > 1.0, 30, "a second past the last send")
            zero = zero_run_start(link.commands(), last) - last
            stale = sum(1 for r in flood.replies if (r.get("reason") or "").startswith("stale"))
    print(f"\nlast teleop message sent -> zero on the robot: {zero * 1e3:.0f} ms "
          f"({flood.sent} sent, {len(flood.replies)} answered, {stale} of them stale)")
    # The deadman runs out from the send time; a tick (20 ms) and a busy machine on top.
    assert zero < deadman + 0.1, f"the robot drove on {zero * 1e3:.0f} ms after the last message was sent"


async def _wrong_logins(base_url: str, n: int) -> list[httpx.Response]:
    async with httpx.AsyncClient(base_url=base_url, timeout=60,
                                 limits=httpx.Limits(max_connections=n)) as c:
        return await asyncio.gather(*(c.post("/api/login", json={"password": f"guess-{i}"})
                                      for i in range(n)))


def _on_loop(loop: asyncio.AbstractEventLoop, fn):
    """``fn()`` run on the server's event loop (where the login guard and the thread limiter
    live), its result here."""
    async def call():
        return fn()

    return asyncio.run_coroutine_threadsafe(call(), loop).result(timeout=30)


def _threads_lent() -> int:
    """How many of the server's worker threads (anyio's default limiter, which FastAPI runs
    sync endpoints on) are taken right now; call it on the server's event loop."""
    import anyio.to_thread

    return int(anyio.to_thread.current_default_thread_limiter().borrowed_tokens)


def test_concurrent_wrong_logins_hold_no_thread_lock_the_client_out_and_never_the_estop(tmp_path):
    import threading

    link = TimedSimLink("facing", seed=0, time_scale=1.0)
    with live_server(tmp_path / "data", password=PASSWORD, time_scale=1.0, estop_port=0,
                     link_factory=lambda c, s: link) as srv:
        direct = f"http://127.0.0.1:{srv.app.state.estop_listener.port}"
        answers: list[httpx.Response] = []
        flood = threading.Thread(target=lambda: answers.extend(asyncio.run(_wrong_logins(srv.url, 200))))
        t_flood = time.monotonic()
        flood.start()
        # The guesses are in once the client is locked out: the ten wrong ones sleep their
        # growing delay (the last six 4 s each), the rest are refused at once.
        guard, loop = srv.app.state.auth.guard, srv.app.state.event_loop
        wait_for(lambda: _on_loop(loop, lambda: guard.locked_for("127.0.0.1", time.monotonic())) > 0,
                 60, "the lockout")
        to_lockout = time.monotonic() - t_flood
        # The fault this guards against: the delay slept on the worker threads that sync
        # endpoints wait for. Ask the server's own loop how many it lends out while the ten
        # still wait: none. (Timing the main route cannot tell: its answer also waits behind
        # the parsing of the 200 requests, over 1 s on a loaded machine.)
        held = _on_loop(loop, _threads_lent)
        health = []
        with httpx.Client(base_url=srv.url, timeout=30) as c:
            for _ in range(3):
                t0 = time.monotonic()
                assert c.get("/api/health").status_code == 200  # a sync endpoint: the thread pool
                health.append(time.monotonic() - t0)
        # The listener's route and the main one (the console presses both): the 200 ms bound
        # is the listener's; the main route waits behind the 200 requests on the event loop
        # (printed), but no longer behind held threads (asserted above).
        answer, zero, _ = timed_estop(direct, link.commands)
        main_answer, _, _ = timed_estop(srv.url, link.commands, settle=0.05)
        flood.join(60)
        codes = [r.status_code for r in answers]
        assert len(codes) == 200 and set(codes) <= {401, 429}, codes
        assert codes.count(401) == srv.app.state.auth.guard.policy.lockout_after, codes.count(401)
        locked = next(r for r in answers if r.status_code == 429)
        assert int(locked.headers["retry-after"]) > 0 and "try again" in locked.json()["detail"]
        # Locked out: the right password is refused too, from this client ...
        r = httpx.post(f"{srv.url}/api/login", json={"password": PASSWORD}, timeout=30)
        assert r.status_code == 429, r.text
        # ... but the E-STOP needs no login, and still works.
        answer2, _, body = timed_estop(srv.url, link.commands, settle=0.05)
        assert body["estop"] is True
    print(f"\nduring 200 wrong logins: health {max(health) * 1e3:.0f} ms, E-STOP answer "
          f"{answer * 1e3:.0f} ms (main route {main_answer * 1e3:.0f} ms), zero {zero * 1e3:.0f} ms; "
          f"locked out after {to_lockout:.1f} s: E-STOP {answer2 * 1e3:.0f} ms")
    # (Before, 200 guesses of 0.25 s each on the 40 worker threads held the E-STOP >= 1.25 s;
    # the health poll, a sync endpoint, is printed: on a loaded machine its first answer waits
    # behind the parsing of the 200 requests on the event loop.)
    assert answer < BOUND and zero < BOUND
    assert held == 0, f"{held} worker threads held by wrong logins"
    # A delay slept on the event loop itself (holding no worker thread) would serialise the
    # ten: the tenth guess, which locks the client out, would come in after 23.75 s of them.
    assert to_lockout < 15.0, to_lockout
    assert main_answer < 4.0  # a loose bound, below one lockout delay


def test_wrong_passwords_wait_longer_each_time():
    from app.web.throttle import LoginGuard, LoginPolicy

    g = LoginGuard(LoginPolicy(base_delay_s=0.25, max_delay_s=4.0, lockout_after=10, window_s=300))
    assert [g.failed("a", float(i)) for i in range(7)] == [0.25, 0.5, 1.0, 2.0, 4.0, 4.0, 4.0]
    assert g.failed("b", 0.0) == 0.25  # per client
    g.succeeded("a")
    assert g.failed("a", 10.0) == 0.25
    assert g.failed("c", 0.0) == 0.25 and g.failed("c", 400.0) == 0.25  # out of the window: forgotten


def test_ten_wrong_passwords_lock_the_client_out_for_the_lockout_time():
    from app.web.throttle import LoginGuard, LoginPolicy

    g = LoginGuard(LoginPolicy(lockout_after=3, lockout_s=60.0))
    for t in (0.0, 1.0):
        g.failed("a", t)
    assert g.locked_for("a", 1.5) == 0.0
    g.failed("a", 2.0)
    assert g.locked_for("a", 2.0) == pytest.approx(60.0) and g.locked_for("b", 2.0) == 0.0
    assert g.locked_for("a", 61.0) == pytest.approx(1.0) and g.locked_for("a", 62.5) == 0.0


def test_token_bucket_allows_the_burst_then_the_rate():
    from app.control.pacing import TokenBucket

    b = TokenBucket(rate=10.0, burst=3.0)
    assert [b.take(0.0) for _ in range(4)] == [True, True, True, False]
    assert not b.take(0.05) and b.take(0.1)  # one token per 0.1 s
    assert [b.take(10.0) for _ in range(4)] == [True, True, True, False]  # refilled to the burst only


def test_send_clock_maps_a_queued_message_to_when_it_was_sent():
    from app.control.pacing import SendClock

    c = SendClock(drift=1e-3)
    # Client clock 1000 s ahead of ours; 2 ms one-way delay.
    assert c.local(1000.0, 0.002) == pytest.approx(0.002)
    assert c.local(1000.1, 0.101) == pytest.approx(0.101)  # faster through: the offset drops
    # A message sent at 1000.2 that waited 3 s in a queue is mapped to 0.201, not 3.2.
    assert c.local(1000.2, 3.2) == pytest.approx(0.201 + 1e-3 * 3.099)
    # A client clock slower than ours by 500 ppm is followed.
    c2 = SendClock(drift=1e-3)
    ages = [t - c2.local(t * (1 - 5e-4), t) for t in range(0, 3600, 10)]
    assert max(ages) < 0.01


def test_logout_closes_the_sessions_teleop_socket_and_stops_the_robot(tmp_path):
    with serve(tmp_path, time_scale=5.0) as s, s.c.websocket_connect(f"/ws/teleop?token={s.token}") as ws:
        ws.send_text(json.dumps({"deadman": True, "v": 0.3, "omega": 0.0, "t": time.monotonic() * 1e3}))
        assert ws.receive_json()["ok"] is True
        assert s.post("/api/logout").status_code == 204
        assert s.lab.loop.teleop_held is False
        with pytest.raises(WebSocketDisconnect) as closed:
            for _ in range(10):
                ws.send_text(json.dumps({"deadman": True, "v": 0.3, "omega": 0.0,
                                         "t": time.monotonic() * 1e3}))
                ws.receive_json()
        assert closed.value.code == 4401 and "logged out" in closed.value.reason


def test_an_expired_session_closes_its_teleop_socket(tmp_path):
    from app.web.auth import token_hash

    with serve(tmp_path, time_scale=5.0) as s, s.c.websocket_connect(f"/ws/teleop?token={s.token}") as ws:
        ws.send_text(json.dumps({"deadman": True, "v": 0.3, "omega": 0.0, "t": time.monotonic() * 1e3}))
        assert ws.receive_json()["ok"] is True
        s.lab.store.drop_token(token_hash(s.token))  # as its 12 h running out would
        with pytest.raises(WebSocketDisconnect) as closed:
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                ws.send_text(json.dumps({"deadman": True, "v": 0.3, "omega": 0.0,
                                         "t": time.monotonic() * 1e3}))
                ws.receive_json()
                time.sleep(0.05)
        assert closed.value.code == 4401 and "session ended" in closed.value.reason
        assert s.lab.loop.teleop_held is False


def test_a_binary_teleop_frame_closes_the_socket_with_the_reason(tmp_path):
    with serve(tmp_path, time_scale=5.0) as s:
        with s.c.websocket_connect(f"/ws/teleop?token={s.token}") as ws:
            ws.send_bytes(b'{"deadman": true, "v": 0.3}')
            with pytest.raises(WebSocketDisconnect) as closed:
                ws.receive_json()
            assert closed.value.code == 1003 and "JSON text" in closed.value.reason
        assert s.lab.loop.teleop_held is False


def test_one_sessions_teleop_flood_does_not_drop_another_sessions_paced_messages(tmp_path):
    """The rate limit is per session: a runaway tab (or script) with one login cannot eat the
    rate of the experimenter's console on the same machine (all loopback clients share one
    address, so a bucket per address made them share it)."""
    link = TimedSimLink("facing", seed=0, time_scale=1.0)
    with live_server(tmp_path / "data", password=PASSWORD, time_scale=1.0,
                     link_factory=lambda c, s: link) as srv:
        flooder, console = login(srv.url), login(srv.url)
        with TeleopFlood(srv.port, flooder, v=V) as flood:
            wait_for(lambda: flood.sent > 200, 30, "the flood under way")
            with TeleopFlood(srv.port, console, v=0.2, hz=20) as paced:
                wait_for(lambda: paced.sent >= 30, 60, "30 paced console messages")
                paced.stop_sending()
                sent = paced.sent
                wait_for(lambda: len(paced.replies) >= sent, 30,
                         f"an answer to each of the console's {sent} messages (got {len(paced.replies)})")
            assert len(flood.replies) < flood.sent, "the flood itself is over the rate and thinned"


def test_the_estop_listener_stops_the_robot_while_the_main_servers_event_loop_is_stuck(tmp_path):
    """One handler that blocks the main server's event loop (3 s here) holds up its
    POST /api/estop for as long; the listener's own loop answers and zeroes the robot."""
    link = TimedSimLink("facing", seed=0, time_scale=1.0)
    with live_server(tmp_path / "data", password=PASSWORD, time_scale=1.0, estop_port=0,
                     link_factory=lambda c, s: link) as srv:
        listener = srv.app.state.estop_listener
        assert httpx.get(f"{srv.url}/api/estop", timeout=30).json() == {"estop": False, "direct_port": listener.port}
        running_trial(srv.url, PASSWORD, PERSON)
        wait_for(lambda: moving_at_all(link.commands(), time.monotonic() - 0.2), 30, "the robot to drive")
        srv.app.state.event_loop.call_soon_threadsafe(time.sleep, 3.0)  # the main loop stuck
        time.sleep(0.2)
        main_answer: list[float] = []

        def press_main() -> None:
            t = time.monotonic()
            httpx.post(f"{srv.url}/api/estop?press=p1", timeout=30)
            main_answer.append(time.monotonic() - t)

        behind = threading.Thread(target=press_main)
        behind.start()
        answer, zero, body = timed_estop(f"http://127.0.0.1:{listener.port}", link.commands, path="/api/estop?press=p1")
        behind.join(30)
        assert body["estop"] is True and isinstance(body["aborted_trial"], int)
        wait_for(lambda: srv.lab.store.trial(body["aborted_trial"]).state != "running", 30, "the abort recorded")
        # One press by two routes: recorded once.
        assert [e["kind"] for e in srv.lab.store.events()].count("estop") == 1
    print(f"\nE-STOP with the main loop stuck: listener answer {answer * 1e3:.0f} ms, zero {zero * 1e3:.0f} ms; "
          f"the main route answered after {main_answer[0] * 1e3:.0f} ms")
    assert main_answer[0] > 2.0, "the main route was not held up: the test did not block its loop"
    assert zero < BOUND and answer < BOUND, (answer, zero)


def moving_at_all(cmds, since: float) -> bool:
    return any(v != 0.0 for t, v, _ in cmds if t > since)


def test_a_late_copy_of_a_cleared_press_does_not_latch_again(tmp_path):
    """The console sends a press by two routes; if the slower copy arrives after the
    experimenter cleared that press, it is not a new stop (nobody pressed again)."""
    with serve(tmp_path, time_scale=5.0) as s:
        assert s.c.post("/api/estop?press=p1").json()["estop"] is True
        assert s.post("/api/estop/clear").status_code == 200
        late = s.c.post("/api/estop?press=p1").json()
        assert late["estop"] is False and "handled already" in late["detail"]
        assert s.lab.loop.estop_latched is False
        assert s.c.post("/api/estop?press=p2").json()["estop"] is True  # a new press stops
        assert s.c.post("/api/estop").json()["estop"] is True  # and so does one without an id
        kinds = [e["kind"] for e in s.lab.store.events() if e["kind"].startswith("estop")]
        assert kinds == ["estop", "estop_clear", "estop", "estop"]  # nothing for the late copy
