"""The trial server: ``create_app(config)`` builds the FastAPI app (no import-time globals).

The lifespan owns the store (``<data>/pedsafe.db``), the robot link and the lab
(control loop + worker); the routers in app/web/routes/ reach them via ``app.state``.
``static/`` is served at ``/`` (console.html, survey.html, results.html); OpenAPI
at ``/docs`` (Swagger UI from packaged files: app.web.api_docs).

Errors: 422 names the field (pydantic's ``detail`` list with ``loc``, or a
string "field: message"); 404 unknown id; 409 a state conflict with the reason;
401 no/unknown token; 403 a survey token where the experimenter's is needed; 503 storage
failed (a full disk, a lost database: nothing was saved, retry later).
"""

from __future__ import annotations

import asyncio
import logging
import re
from collections.abc import Callable, Sequence
from contextlib import asynccontextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles
from sqlalchemy.exc import OperationalError
from starlette.routing import compile_path

from app.common.palette import palette_js
from app.control.ticks import TickSink
from app.lab.commits import CommitDeferred, describe
from app.lab.service import MIN_FREE_BYTES, Lab
from app.store.repository import NotFound, Store
from app.study.protocol import InvalidInput, ProtocolError
from app.web.api_docs import add_api_docs
from app.web.auth import Auth, bearer, resolve_password
from app.web.guards import HostGuard, SecurityHeaders, allowed_host_names, view_origin_hosts
from app.web.responses import EVERYWHERE
from app.web.routes import auth as auth_api
from app.web.routes import estop, participants, results, study, survey, telemetry, teleop, trials
from robot_link.base import RobotLink, SimulatedFlag

log = logging.getLogger("pedsafe.server")

STATIC_DIR = Path(__file__).resolve().parents[2] / "static"
LINKS = ("sim", "zenoh")


@dataclass
class ServerConfig:
    """``link_factory(config, scenario) -> RobotLink`` overrides ``link``; ``sinks(lab)``
    returns extra tick sinks (viser view, rerun recorder) once the lab exists."""

    data_dir: Path = Path("data")
    host: str = "127.0.0.1"
    port: int = 8000
    link: str = "sim"
    time_scale: float = 1.0
    # --sensing / --base with --link sim: how the simulated robot senses and moves
    # (nav_core.sensing.SimModel; "ideal" both: today's exact simulation)
    sensing: str = "ideal"
    base: str = "ideal"
    zenoh_config: Path | None = None  # --zenoh-config: a zenoh JSON5 file for --link zenoh
    robot_config: Path | None = None  # --robot-config: the lab's robot.toml for --link zenoh
    # --zenoh-mode / --zenoh-connect / --zenoh-listen: override both files (None: as they say)
    zenoh_mode: str | None = None
    zenoh_connect: tuple[str, ...] | None = None
    zenoh_listen: tuple[str, ...] | None = None
    # --realtime: SCHED_FIFO priority of the sensor-to-command path (robot_link/realtime.py);
    # None: off for the simulator, robot.toml [realtime] for the robot
    realtime: int | None = None
    password: str | None = None
    database_url: str | None = None
    link_factory: Callable[[ServerConfig, str], RobotLink] | None = None
    sinks: Callable[[Lab], Sequence[TickSink]] | None = None
    run_loop: bool = True
    view: bool = False  # the viser 3D view (app/view/viser_view.py) as a tick sink
    view_port: int = 8080
    view_host: str = "127.0.0.1"
    view_blinded: bool = False  # the 3D view hides the field, forces, predictions while blinded
    rerun: bool = False  # one rerun recording per trial in <data>/recordings (app/recording/writer.py)
    min_free_mb: float = MIN_FREE_BYTES / 2**20  # --min-free-mb: no trial is armed with less free
    allowed_hosts: tuple[str, ...] = ()  # --allowed-host: more Host names to answer (app/web/guards.py)
    # --estop-port: the E-STOP's own listener (app/web/estop_listener.py), next free port if
    # taken, 0 any free one; None: none (the main server's POST /api/estop only)
    estop_port: int | None = None
    static_dir: Path = STATIC_DIR


def _factory(spec: str):
    import importlib

    mod, _, attr = spec.partition(":")
    try:
        return getattr(importlib.import_module(mod), attr)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"link: cannot load {spec!r} ({exc})") from None


def check_link(config: ServerConfig) -> None:
    """Fail early (ValueError naming ``link``) if the link cannot even be imported."""
    if config.link_factory is not None:
        return
    if config.link == "sim":
        _factory("robot_link.sim_link:SimLink")
    elif config.link == "zenoh":
        _factory("robot_link.zenoh.link:ZenohLink")
    elif ":" in config.link:
        _factory(config.link)
    else:
        raise ValueError(f"link: expected one of {', '.join(LINKS)} or module:factory, got {config.link!r}")


def make_link(config: ServerConfig, scenario: str) -> RobotLink:
    """The robot: the embedded simulator by default, or the real one over zenoh."""
    if config.link == "sim":
        from nav_core.sensing import SimModel
        from robot_link.sim_link import SimLink
        from robot_link.sim_sensing import observers_for

        sim = SimModel.named(config.sensing, config.base)
        return SimLink(scenario_name=scenario, seed=0, time_scale=config.time_scale, sim=sim,
                       observers=observers_for(sim), realtime_priority=config.realtime or 0)
    if config.link == "zenoh":
        import robot_link.zenoh.link as zl
        from nav_core.scenarios import make_scenario
        from robot_link.config import link_config

        cfg = link_config(config.robot_config, config.zenoh_config, mode=config.zenoh_mode,
                          connect=config.zenoh_connect, listen=config.zenoh_listen)
        if config.realtime is not None:
            from dataclasses import replace

            from robot_link.config import RealtimeSettings

            cfg = replace(cfg, realtime=RealtimeSettings(config.realtime))
        # The study's scenario's goal in the odom frame until a trial is armed, which places
        # it (robot.toml [trial] goal, app/lab/trial_world.py).
        return zl.open_link(cfg, goal=make_scenario(scenario).robot_goal)
    if ":" in config.link:  # "package.module:factory", any RobotLink of your own
        return _factory(config.link)()
    raise ValueError(f"link: expected one of {', '.join(LINKS)} or module:factory, got {config.link!r}")


def create_app(config: ServerConfig | None = None) -> FastAPI:
    config = config or ServerConfig()
    data_dir = Path(config.data_dir)
    password = config.password
    if password is None:
        password, _ = resolve_password(data_dir, config.host)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        store = Store.open(data_dir, config.database_url)
        link = None
        lab = None
        listener = None
        helpers: list[Any] = []
        app.state.view = None
        app.state.estop_listener = None
        try:
            scenario = store.study()["settings"]["scenario"]
            link = (config.link_factory or make_link)(config, scenario)
            # A link that says (ZenohLink: is `pedsafe emulate` at the other end?) is asked live,
            # at each arm; one that does not is simulated unless it was chosen as the real robot.
            lab = Lab(store, link, time_scale=config.time_scale,
                      simulated=not isinstance(link, SimulatedFlag) and config.link != "zenoh",
                      min_free_bytes=int(config.min_free_mb * 2**20))
            if config.sinks is not None:
                lab.loop.sinks.extend(config.sinks(lab))
            if config.view:
                from app.view.guard import ViewPolicy
                from app.view.viser_view import ViserView

                # The view has no login of its own: it binds the loopback unless asked
                # otherwise, refuses foreign Origins, and takes edits only from a client that
                # brings the experimenter's token (app/view/guard.py).
                guard = ViewPolicy(authorize=lambda token: _is_experimenter(app, token),
                                   allowed_hosts=view_origin_hosts(config.host, config.view_host,
                                                                   config.allowed_hosts))
                view = ViserView(host=config.view_host, port=config.view_port,
                                 simulated=lab.simulated, nav_source=lab.nav_source,
                                 blinded=lambda: bool(lab.store.study()["settings"]["blinded"]),
                                 blind_view=config.view_blinded,
                                 on_params_change=lab.params_change, guard=guard,
                                 load_series=lambda tid: _replay_series(lab.store, tid)).start()
                helpers.append(view)
                lab.loop.sinks.append(view)
                app.state.view = view
            if config.rerun:
                from app.recording.writer import TrialRecorder

                recorder = TrialRecorder(data_dir / "recordings", stem=store.file_stem).start()
                helpers.append(recorder)
                lab.loop.sinks.append(recorder)
                lab.recordings_dir = recorder.out_dir
            lab.open(run_loop=config.run_loop)
            if config.estop_port is not None:
                from app.web.estop_listener import EstopListener

                listener = EstopListener(lab, config.host, config.estop_port).start()
                if listener.started:
                    app.state.estop_listener = listener
                else:  # not advertised: the console presses the main route alone
                    log.error("the E-STOP listener did not start; POST /api/estop on the main port only")
                    listener.stop()
                    listener = None
            if lab.recovered:
                log.warning("trials interrupted by the last shutdown: %s (re-queued)", lab.recovered)
            app.state.lab = lab
            app.state.event_loop = asyncio.get_running_loop()  # the main server's (not the E-STOP listener's)
            app.state.auth = Auth(password, store)
            app.state.teleop_sockets = teleop.TeleopSockets()
            app.state.config = config
            yield
        finally:
            if listener is not None:  # before the lab it presses on
                listener.stop()
            if lab is not None:
                lab.close()
            for helper in reversed(helpers):
                try:
                    helper.stop()
                except Exception:
                    log.exception("could not stop %r", helper)
            if link is not None:
                link.close()
            store.close()

    app = FastAPI(title="pedsafe trial server", version="0.1.0", lifespan=lifespan, responses=EVERYWHERE,
                  docs_url=None, redoc_url=None,  # app.web.api_docs: from packaged files
                  description="Human-robot passing trials: study, participants, trials, survey, "
                              "E-STOP, teleop, telemetry, results.")

    @app.exception_handler(ProtocolError)
    async def _conflict(request: Request, exc: ProtocolError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=409)

    @app.exception_handler(NotFound)
    async def _not_found(request: Request, exc: NotFound) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=404)

    @app.exception_handler(RequestValidationError)
    async def _unprocessable(request: Request, exc: RequestValidationError) -> JSONResponse:
        # FastAPI echoes each bad input back; a NaN or inf there is not valid JSON, so
        # send only where and what, which always names the field.
        errors = [{"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", "")}
                  for e in exc.errors()]
        return JSONResponse({"detail": errors}, status_code=422)

    @app.exception_handler(OperationalError)
    async def _storage_failed(request: Request, exc: OperationalError) -> JSONResponse:
        # A full disk or a lost database: say so (503, retry later), never a bare 500.
        return JSONResponse({"detail": f"storage failed ({describe(exc)}): nothing was saved; "
                                       "try again once the disk has space or the database is back"},
                            status_code=503, headers={"Retry-After": "5"})

    @app.exception_handler(CommitDeferred)
    async def _commit_deferred(request: Request, exc: CommitDeferred) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=503, headers={"Retry-After": "5"})

    @app.exception_handler(InvalidInput)
    async def _invalid(request: Request, exc: InvalidInput) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=422)

    @app.exception_handler(ValueError)
    async def _internal(request: Request, exc: ValueError) -> JSONResponse:
        # Not the client's input (that is InvalidInput or pydantic's 422): a bug, said as one.
        log.error("%s %s failed", request.method, request.url.path, exc_info=exc)
        return JSONResponse({"detail": "internal error"}, status_code=500)

    for module in (auth_api, study, participants, trials, survey, estop, teleop, telemetry, results):
        app.include_router(module.router)
    add_api_docs(app)

    def view_port() -> int | None:
        view = getattr(app.state, "view", None)
        return None if view is None else view.port

    def estop_port() -> int | None:
        listener = getattr(app.state, "estop_listener", None)
        return None if listener is None else listener.port

    app.add_middleware(SecurityHeaders, view_port=view_port, estop_port=estop_port)
    app.add_middleware(HostGuard, allowed=allowed_host_names(config.host, config.allowed_hosts))

    @app.get("/api/view", tags=["safety"])
    def view_url(request: Request) -> dict:
        """Where the viser 3D view is served (``url`` null when the server runs without it).
        With the experimenter's token, ``edit_url`` opens it with edit rights (the navigator
        controls in simulation); without, the view is read-only."""
        view = getattr(request.app.state, "view", None)
        if view is None:
            return {"url": None, "edit_url": None}
        url = f"{request.url.scheme}://{request.url.hostname}:{view.port}/"
        token = bearer(request)
        edit = view.edit_url(url, token) if token and _is_experimenter(request.app, token) else None
        return {"url": url, "edit_url": edit}

    @app.get("/", include_in_schema=False)
    def index() -> RedirectResponse:
        return RedirectResponse("/console.html")

    @app.get("/js/palette.js", include_in_schema=False)
    def palette() -> Response:
        """The force colours (app.common.palette) as the ES module the console imports."""
        return Response(palette_js(), media_type="text/javascript")

    if Path(config.static_dir).is_dir():
        app.mount("/", _Static(app, directory=config.static_dir, html=True), name="static")
    return app


def _is_experimenter(app: FastAPI, token: str | None) -> bool:
    auth = getattr(app.state, "auth", None)
    who = None if auth is None else auth.who(token)
    return who is not None and who[0] == "experimenter"




class _Static(StaticFiles):
    """The pages at ``/``; a method no route takes answers 405 with the ``Allow`` header HTTP
    requires (the mount at ``/`` catches what the API's routes refuse, and StaticFiles' own 405
    has none): the methods the OpenAPI document gives that path, else GET and HEAD."""

    def __init__(self, app: FastAPI, **kw: Any) -> None:
        super().__init__(**kw)
        self._app = app
        self._paths: list[tuple[re.Pattern[str], list[str]]] | None = None

    def _api_methods(self, path: str) -> list[str] | None:
        """The methods of the API path ``path`` is (None: not an API path)."""
        if self._paths is None:
            self._paths = [(compile_path(template)[0], sorted(m.upper() for m in ops))
                           for template, ops in self._app.openapi()["paths"].items()]
        for regex, methods in self._paths:
            if regex.match(path):
                return methods
        return None

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await super().__call__(scope, receive, send)
            return
        api = self._api_methods(scope["path"])
        allow = api if api is not None else ["GET", "HEAD"]
        if scope["method"] not in allow:
            await JSONResponse({"detail": "Method Not Allowed"}, status_code=405,
                               headers={"Allow": ", ".join(allow)})(scope, receive, send)
            return
        await super().__call__(scope, receive, send)


def _replay_series(store: Store, trial_id: int):
    """A finished trial's saved 50 Hz series as the 3D view's replay (None if it has none)."""
    from app.store.series import load_series
    from app.view.scene import series_from_arrays

    tr = store.trial(trial_id)
    if not tr.series_path:
        return None
    return series_from_arrays(load_series(store.data_dir / tr.series_path))
