"""What every response of the trial server carries, and which Host names it answers to.

Two pure ASGI middlewares, so they cover the API, the static pages and the websockets alike:

* ``HostGuard`` answers only requests whose ``Host`` is this server's: the loopback names, the
  configured ``--host``, the machine's own names, any IP literal, and ``--allowed-host``. A web
  page of another site that rebinds its own DNS name to 127.0.0.1 (DNS rebinding) sends its own
  name as Host and is refused, so it can read nothing; an IP literal cannot be rebound, so it is
  always allowed (the tablet reaches the server by address). Starlette's ``TrustedHostMiddleware``
  matches names only, not "any IP literal", hence this one.
* ``SecurityHeaders`` adds ``X-Content-Type-Options: nosniff``, ``X-Frame-Options: DENY``,
  ``Referrer-Policy: no-referrer`` (a survey link carries its token in the query) and a
  Content-Security-Policy: scripts, styles sheets and connections from this origin only, frames
  only from the 3D view's port; style attributes are allowed (the pages use them, no script).
  The ``/docs`` page (Swagger UI, served from the swagger-ui-py package's files, no CDN) starts
  with an inline script, so it gets no CSP (still nosniff and no framing).
"""

from __future__ import annotations

import ipaddress
import socket
from collections.abc import Callable, Iterable

from starlette.datastructures import Headers, MutableHeaders
from starlette.responses import PlainTextResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

LOOPBACK_NAMES = ("localhost", "localhost.localdomain", "ip6-localhost", "ip6-loopback")
DOCS_PATHS = ("/docs", "/redoc")


def host_name(host_header: str) -> str:
    """The name of a Host header without its port, lower case (``[::1]:8000`` -> ``::1``)."""
    h = host_header.strip().lower()
    if h.startswith("["):
        return h[1:h.find("]")] if "]" in h else h[1:]
    return h.rsplit(":", 1)[0] if h.count(":") == 1 else h


def is_ip_literal(name: str) -> bool:
    try:
        ipaddress.ip_address(name)
    except ValueError:
        return False
    return True


def allowed_host_names(host: str, extra: Iterable[str] = ()) -> frozenset[str]:
    """The names the server answers to when it listens on ``host`` (see the module doc)."""
    names = {*LOOPBACK_NAMES, host_name(host)}
    for own in (socket.gethostname(), socket.getfqdn()):
        if own:
            names |= {own.lower(), f"{own.lower()}.local"}
    return frozenset(n for n in names | {host_name(e) for e in extra} if n)


class HostGuard:
    """Refuse (HTTP 400; a websocket before accept: 403) a Host not in ``allowed`` nor an IP."""

    def __init__(self, app: ASGIApp, allowed: frozenset[str]) -> None:
        self.app = app
        self.allowed = allowed

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        name = host_name(Headers(scope=scope).get("host", ""))
        if name in self.allowed or is_ip_literal(name):
            await self.app(scope, receive, send)
            return
        if scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 1008, "reason": "unknown Host header"})
            return
        shown = name[:64] or "(none)"
        await PlainTextResponse(f"Host {shown!r} is not this server (DNS rebinding?): use its address, "
                                "or start it with --allowed-host NAME", status_code=400)(scope, receive, send)


class SecurityHeaders:
    """Add the headers of the module doc to every HTTP response; ``view_port()`` is the 3D
    view's port and ``estop_port()`` the E-STOP listener's (None without them), read per
    response since both may pick a free one."""

    def __init__(self, app: ASGIApp, view_port: Callable[[], int | None],
                 estop_port: Callable[[], int | None] = lambda: None) -> None:
        self.app = app
        self.view_port = view_port
        self.estop_port = estop_port

    def csp(self) -> str:
        port, estop = self.view_port(), self.estop_port()
        frames = f"'self' http://*:{port} https://*:{port}" if port else "'self'"
        connect = f"'self' http://*:{estop} https://*:{estop}" if estop else "'self'"
        return ("default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
                f"img-src 'self' data: blob:; connect-src {connect}; font-src 'self'; object-src 'none'; "
                f"frame-src {frames}; frame-ancestors 'none'; base-uri 'none'; form-action 'self'")

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        docs = scope.get("path", "").startswith(DOCS_PATHS)

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = MutableHeaders(scope=message)
                headers.setdefault("X-Content-Type-Options", "nosniff")
                headers.setdefault("X-Frame-Options", "DENY")
                headers.setdefault("Referrer-Policy", "no-referrer")
                if not docs:
                    headers.setdefault("Content-Security-Policy", self.csp())
            await send(message)

        await self.app(scope, receive, send_with_headers)
