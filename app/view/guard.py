"""The 3D view's port guarded: foreign Origins refused, edits only with the experimenter's
token, every client's messages rate-limited.

Why a module of its own: viser serves its page and its websocket on one port with no
login, and a page on any site the experimenter visits can open a websocket to it (the
browser sends that site's ``Origin``; viser never looks). Without this a foreign page could
move the SFM sliders, and a flood of camera messages perturbed the 50 Hz loop. viser 1.1
offers no public hook for the handshake or for incoming messages (its docs and source
were read for one), so this wraps the two places every connection and every message pass
through, and nothing else:

* ``ViserServer._websock_server.on_client_connect``: its callbacks run inside viser's
  connection handler before that connection's messages are read, with the connection's
  HTTP request in ``_live_connections[client_id].request``. There the ``Origin`` is
  checked (a foreign one: the socket is closed with 1008 before any of its messages is
  handled; no ``Origin`` at all is a non-browser client, which gets read-only access like
  any other client without the token) and the ``token`` query parameter of the websocket
  URL is checked with ``authorize`` (the experimenter's bearer token). The view's page
  passes it when opened as ``/?websocket=<ws url with ?token=...>`` (``GET /api/view``
  gives the console that URL).
* ``_handle_incoming_message`` of the server and of each client connection (viser calls
  both for every message): a message is handled only if within the client's rate
  (``rate_hz``, ``burst``) and, for a client without the token, only if it is one of
  ``READ_ONLY`` (its camera): GUI edits, uploads, button holds and pointer events of a
  read-only client are dropped, so the navigator's parameters cannot be changed from it.
  A client whose dropped messages pass ``flood_drops`` in a second is no browser (a camera
  drag sends one per frame): its socket is closed (1008), since even dropping a flood
  message by message holds the GIL that the control loop and the E-STOP need.

``test_view_guard`` pins these private names against the installed viser.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qs, urlsplit

from app.control.pacing import TokenBucket

log = logging.getLogger("pedsafe.view")

READ_ONLY = frozenset({"ViewerCameraMessage", "GetRenderResponseMessage"})
LOOPBACK_HOSTS = frozenset({"localhost", "127.0.0.1", "::1", "[::1]"})


def origin_host(origin: str) -> str | None:
    """The host name of an ``Origin`` header (lower case), None if it has none (``null``)."""
    try:
        host = urlsplit(origin).hostname
    except ValueError:
        return None
    return host.lower() if host else None


@dataclass(frozen=True)
class ViewPolicy:
    """``allowed_hosts``: host names an ``Origin`` may have (the loopback's and the
    configured hosts'); ``authorize(token) -> bool``: the token is the experimenter's;
    ``rate_hz``/``burst``: messages per second a client may send (a browser's camera sends
    at most one per frame while dragged)."""

    authorize: Callable[[str], bool]
    allowed_hosts: frozenset[str] = LOOPBACK_HOSTS
    rate_hz: float = 60.0
    burst: float = 120.0
    flood_drops: int = 300  # dropped messages in one second that close the socket

    def origin_ok(self, origin: str | None) -> bool:
        if origin is None:
            return True  # not a browser: no cross-site page behind it; read-only without the token
        host = origin_host(origin)
        return host is not None and host in self.allowed_hosts


@dataclass
class _Gate:
    editor: bool
    bucket: TokenBucket
    closed: bool = False
    last: Any = None  # the last message judged (viser hands each to two handlers)
    verdict: bool = False
    connection: Any = None  # viser's connection, to close a flooding client
    drops: int = 0  # dropped since ``window``
    window: float = 0.0  # [s, monotonic] start of the current second
    flooding: bool = False


@dataclass
class GuardStats:
    judged: int = 0  # messages seen from clients let in
    refused_origins: int = 0
    refused_edits: int = 0
    over_rate: int = 0
    closed_floods: int = 0
    editors: int = 0
    readers: int = 0


class ViewGuard:
    """Attach with ``ViewGuard(policy).attach(viser_server)`` before any client connects."""

    def __init__(self, policy: ViewPolicy) -> None:
        self.policy = policy
        self.stats = GuardStats()
        self._gates: dict[int, _Gate] = {}

    def _admits(self, client_id: int, message: Any) -> bool:
        gate = self._gates.get(client_id)
        if gate is None or gate.closed:
            return False
        if message is gate.last:
            return gate.verdict
        name = type(message).__name__
        self.stats.judged += 1
        now = time.monotonic()
        if not gate.bucket.take(now):
            self.stats.over_rate += 1
            if now - gate.window > 1.0:
                gate.window, gate.drops = now, 0
            gate.drops += 1
            gate.flooding = gate.drops > self.policy.flood_drops
            ok = False
        elif not gate.editor and name not in READ_ONLY:
            self.stats.refused_edits += 1
            ok = False
        else:
            ok = True
        gate.last, gate.verdict = message, ok
        return ok

    def attach(self, server: Any) -> None:
        ws = server._websock_server
        live = ws._live_connections
        server_handle = ws._handle_incoming_message

        async def handle(client_id, message) -> None:
            if self._admits(client_id, message):
                await server_handle(client_id, message)

        async def on_connect(conn) -> None:
            connection = live.get(conn.client_id)
            request = getattr(connection, "request", None)
            headers = request.headers if request is not None else {}
            gate = self._gates[conn.client_id] = _Gate(False, TokenBucket(self.policy.rate_hz, self.policy.burst),
                                                       connection=connection)
            conn_handle = conn._handle_incoming_message

            async def handle_conn(client_id, message) -> None:
                if self._admits(client_id, message):
                    await conn_handle(client_id, message)
                elif gate.flooding and not gate.closed:
                    gate.closed = True
                    self.stats.closed_floods += 1
                    log.warning("3D view: closed a client sending over %d messages/s over its rate",
                                self.policy.flood_drops)
                    if gate.connection is not None:
                        await gate.connection.close(1008, "message flood: over the 3D view's rate")

            conn._handle_incoming_message = handle_conn
            origin = headers.get("Origin")
            if connection is None or not self.policy.origin_ok(origin):
                gate.closed = True
                self.stats.refused_origins += 1
                log.warning("3D view: refused a websocket from Origin %r", origin)
                if connection is not None:
                    await connection.close(1008, "foreign Origin refused")
                return
            token = parse_qs(urlsplit(request.path).query).get("token", [""])[0] if request is not None else ""
            try:
                gate.editor = bool(token) and bool(await asyncio.to_thread(self.policy.authorize, token))
            except Exception:  # read-only, then
                log.exception("3D view: could not check a client's token")
            if gate.editor:
                self.stats.editors += 1
            else:
                self.stats.readers += 1

        def on_disconnect(conn) -> None:
            self._gates.pop(conn.client_id, None)

        ws._handle_incoming_message = handle
        ws.on_client_connect(on_connect)
        ws.on_client_disconnect(on_disconnect)
