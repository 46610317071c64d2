"""The E-STOP's own listener: ``POST /api/estop`` on a port, a thread and an event loop of
its own.

Why: the main server's event loop serves everything else (pages, the API, logins, the
telemetry and teleop sockets), and a request waits behind whatever that loop is doing: a
flood of logins or health polls, a burst of teleop messages, one handler that blocks.
Here nothing else is queued. The listener shares only the GIL with the rest of the
process, which Python hands over within its switch interval; on a link with a real-time
path its thread runs real-time too, below that path (``LISTENER_PRIORITY``). The console sends every
press here and to the main server at once, with one press id, so the press is recorded
once (``Lab.submit_estop``). Either route stops the robot, and the first answer counts.

Open to anyone who can reach it, as the main route is, and from any page (CORS for any
origin, no credentials): refusing a stop is the wrong failure. Only POST /api/estop (and
its CORS preflight) is served.
"""

from __future__ import annotations

import errno
import logging
import socket
import threading
import time
from typing import TYPE_CHECKING

from starlette.applications import Starlette
from starlette.middleware import Middleware
from starlette.middleware.cors import CORSMiddleware
from starlette.requests import Request
from starlette.responses import JSONResponse
from starlette.routing import Route

from robot_link.base import RealtimeThreads
from robot_link.realtime import RealtimeReport, promote_current

if TYPE_CHECKING:
    from app.lab.service import Lab

log = logging.getLogger("pedsafe.estop")

LISTENER_PRIORITY = 1  # SCHED_FIFO's lowest: above every ordinary thread, below the real-time path


def bind(host: str, port: int) -> socket.socket:
    """A listening socket on ``host:port``, or on a free port when that one is taken (the
    console asks GET /api/estop where it is)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    for p in (port, 0) if port else (0,):
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, p))
        except OSError as exc:
            sock.close()
            if exc.errno != errno.EADDRINUSE or p == 0:
                raise
            log.warning("E-STOP listener: port %d is taken, using a free one", p)
            continue
        sock.listen(64)
        return sock
    raise AssertionError("unreachable")


class EstopListener:
    """``start()`` serves POST /api/estop on ``host:port`` (next free if taken: ``port``
    after construction is the one bound) until ``stop()``."""

    def __init__(self, lab: Lab, host: str = "127.0.0.1", port: int = 0) -> None:
        import uvicorn

        self.lab = lab
        self._sock = bind(host, port)
        self.port: int = self._sock.getsockname()[1]
        app = Starlette(routes=[Route("/api/estop", self._press, methods=["POST"])],
                        middleware=[Middleware(CORSMiddleware, allow_origins=["*"], allow_methods=["POST"],
                                               allow_headers=["*"], max_age=3600)])
        self._server = uvicorn.Server(uvicorn.Config(app, lifespan="off", access_log=False, log_level="warning"))
        self._thread = threading.Thread(target=self._run, name="pedsafe-estop-listener", daemon=True)

    def _run(self) -> None:
        # Real-time when the link's path is (robot.toml [realtime], serve --realtime), at
        # the lowest priority: a press then waits for no ordinary thread (a CPU hog, the main
        # server), but this thread parses whatever anyone sends it, so a flood of junk here
        # must never preempt perception or the command path, which hold higher priorities.
        link = self.lab.link
        if isinstance(link, RealtimeThreads) and link.realtime.as_dict()["priority"] > 0:
            report = link.realtime if isinstance(link.realtime, RealtimeReport) else None
            promote_current(LISTENER_PRIORITY, report, f"{self._thread.name} (priority {LISTENER_PRIORITY})")
        self._server.run(sockets=[self._sock])

    async def _press(self, request: Request) -> JSONResponse:
        from app.web.routes.estop import press

        out = await press(self.lab, request.query_params.get("press"))
        return JSONResponse(out.model_dump())

    def start(self, timeout: float = 30.0) -> EstopListener:
        """Start serving; waits (at most ``timeout`` s) until it serves or has failed, so a
        listener that never came up is never advertised (``started`` says which)."""
        self._thread.start()
        deadline = time.monotonic() + timeout
        while not self._server.started and self._thread.is_alive() and time.monotonic() < deadline:
            time.sleep(0.01)
        return self

    @property
    def started(self) -> bool:
        return bool(self._server.started)

    def stop(self) -> None:
        self._server.should_exit = True
        self._thread.join(timeout=10.0)
        self._sock.close()
