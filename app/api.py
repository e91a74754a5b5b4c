"""The HTTP and WebSocket API on the live session.

In front of the routes, outermost first: the body size limit (413), the per-client write
rate (429, :mod:`app.limits`), then the token (401, :class:`TokenCheck`, on every path when
one is set) and the ``Origin`` of browser writes (403, :mod:`app.origin`). Every response is
strict JSON; no input reaches a 5xx. ``/docs`` (Swagger UI) and ``/redoc`` load their files
from this server (the ``fastapi-offline`` package), so they work offline.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import hmac
import html
import json
import logging
import multiprocessing
import os
import threading
import time
from collections.abc import Callable, Mapping
from concurrent.futures.process import BrokenProcessPool
from contextlib import asynccontextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any
from urllib.parse import parse_qsl, quote, unquote, urlencode

from fastapi import Body, FastAPI, Query, Request, WebSocket
from fastapi import Path as PathParam
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline
from pydantic import ValidationError
from starlette.requests import cookie_parser

from app.compiled_loop import LiveLoop
from app.limits import WRITE_METHODS, BodySizeLimit, Limits, RateLimit
from app.loop import ControlLoop
from app.origin import OriginPolicy
from app.schemas import (
    ControlBody,
    Created,
    HumanBody,
    ObstacleBody,
    ParamsPatch,
    ScenarioName,
    TuneBody,
    depth,
    scenario_body_schema,
    without_none,
)
from app.session import Session
from app.stream import StateFeed, finite
from app.tuning import Tuner
from solver import runner, scenario
from solver.errors import CobotError, ScenarioError, UnknownIdError
from solver.terms import TERM_CLASSES

logger = logging.getLogger(__name__)

STATIC = Path(__file__).resolve().parent.parent / "static"
STREAM_HZ = 30.0
MAX_STREAMS = 64  # websocket clients at once; more are closed with 1013 (try again later)
ScenarioBody = Annotated[dict[str, Any], Body(description="{'name': a shipped scenario} or a whole scenario")]
SCENARIO_OPENAPI = {
    "requestBody": {"content": {"application/json": {"schema": scenario_body_schema(), "example": {"name": "s4-gaze"}}}}
}
MAX_RUN_PERIODS = 12_000  # an offline run through the API: at most 2 min of trajectory at 100 Hz
MAX_PENDING_RUNS = 2  # offline runs running or queued; more get 429
MAX_BODY_DEPTH = 32  # nesting of a scenario body (lists and objects)
ObstacleIdPath = Annotated[str, PathParam(min_length=1, max_length=64)]


def _error(description: str, detail: Any = None) -> dict:
    example = {"detail": description if detail is None else detail}
    return {"description": description, "content": {"application/json": {"example": example}}}


READ_RESPONSES: dict[int | str, dict] = {401: _error("missing or wrong token (only with --token)")}
WRITE_RESPONSES: dict[int | str, dict] = {
    **READ_RESPONSES,
    403: _error("a browser page from a foreign Origin"),
    413: _error("request body over the size limit"),
    422: _error(
        "bad input, naming the field; nothing changed",
        [{"loc": ["collision", "d_s"], "msg": "collision.d_s must be below collision.d_i (got d_s=0.2, d_i=0.15)"}],
    ),
    429: _error("too many write requests from this address; see Retry-After [s]"),
}


class StrictJSONResponse(JSONResponse):
    """JSON without NaN or Infinity tokens: a non-finite number goes out as null."""

    def render(self, content: Any) -> bytes:
        return super().render(finite(content))


TOKEN_COOKIE = "cobot_token"  # HttpOnly; browsers send it to every port of the host (cookies ignore ports)
LOGIN_PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>Cobot IK Studio: token needed</title></head>
<body><h1>Cobot IK Studio</h1><p>This page needs the token the app was started with
(<code>--token</code> or <code>COBOT_TOKEN</code>); the link printed at start-up carries it.</p>
<form method="get" action="{action}"><label>Token <input name="token" type="password" autofocus></label>
<button>Open</button></form></body></html>
"""


@dataclass(frozen=True)
class Refusal:
    """The response that replaces a request without the token: a status, its headers and body."""

    status: int
    headers: dict[str, str]
    body: bytes = b""


class TokenCheck:
    """The app's one token check, for every port it opens (the API and the 3D page).

    A request carries the token as ``Authorization: Bearer TOKEN`` (scripts, trackers), as the
    HttpOnly cookie :data:`TOKEN_COOKIE` (a browser, once it opened a page with ``?token=TOKEN``),
    or, for a websocket, as ``?token=TOKEN``. Every comparison is one
    :func:`hmac.compare_digest` of a whole ``Bearer …`` string, so timing tells nothing about
    the token. Without a token everything is allowed.
    """

    def __init__(self, token: str | None):
        self.token = token

    @property
    def required(self) -> bool:
        return self.token is not None

    def header_ok(self, header: str | None) -> bool:
        """``header`` is exactly ``Bearer TOKEN`` (constant-time comparison of the whole header)."""
        return self.token is None or hmac.compare_digest((header or "").encode(), f"Bearer {self.token}".encode())

    def token_ok(self, value: str | None) -> bool:
        """A bare token (a cookie's, a query's) is exactly TOKEN, through the same comparison."""
        return self.token is None or (value is not None and self.header_ok(f"Bearer {value}"))

    def allows(self, headers: Mapping[str, str], query: Mapping[str, str] | None = None) -> bool:
        """The ``Authorization`` header or the cookie, or (when ``query`` is given) ``?token=``, matches."""
        if self.token is None:
            return True
        cookie = cookie_parser(headers.get("cookie") or "").get(TOKEN_COOKIE)
        return (
            self.header_ok(headers.get("authorization"))
            or self.token_ok(None if cookie is None else unquote(cookie))
            or (query is not None and self.token_ok(query.get("token")))
        )

    def page_gate(self, path: str, query: str, headers: Mapping[str, str]) -> Refusal | None:
        """For a page (any plain GET): None to let it through, else the response instead of it.

        A valid ``?token=`` gets a 303 to the same address without it that sets the cookie, so
        the token leaves the address bar and the page's own requests (its websocket included)
        carry the cookie. A request without the token gets 401 and a small form asking for it,
        nothing of the page.
        """
        if self.token is None:
            return None
        params = parse_qsl(query, keep_blank_values=True)
        given = [value for key, value in params if key == "token"]
        path = "/" + path.lstrip("/")  # never "//host": the redirect stays on this server
        if given and self.token_ok(given[-1]):
            rest = urlencode([(key, value) for key, value in params if key != "token"])
            cookie = f"{TOKEN_COOKIE}={quote(self.token, safe='')}; Path=/; HttpOnly; SameSite=Strict"
            location = path + (f"?{rest}" if rest else "")
            return Refusal(303, {"Location": location, "Set-Cookie": cookie, "Cache-Control": "no-store"})
        if self.allows(headers):
            return None
        body = LOGIN_PAGE.replace("{action}", html.escape(path)).encode()
        return Refusal(
            401,
            {"Content-Type": "text/html; charset=utf-8", "Cache-Control": "no-store", "WWW-Authenticate": "Bearer"},
            body,
        )


def _offline_run(data: dict) -> dict:
    """Runs in a worker process, so an offline run never holds the control loop's GIL."""
    return runner.run(scenario.validate(data))


def landing_page(viewer_url: str | None) -> str:
    """``static/index.html`` with the viewer's address and every term's parameter docs filled in."""
    sections = []
    for term_class in TERM_CLASSES:
        rows = "".join(
            f"<tr><td><code>{p.name}</code></td><td>{html.escape(p.doc)}</td><td><code>{p.default}</code></td></tr>"
            for p in term_class.parameters
        )
        key = term_class.section or "(top level)"
        sections.append(
            f"<h3><code>{key}</code></h3><p>{html.escape(term_class.doc)}</p>"
            f"<table><tr><th>key</th><th>what it does</th><th>default</th></tr>{rows}</table>"
        )
    viewer = (
        f'<a href="{viewer_url}">the 3D tuning page</a>'
        if viewer_url
        else "the 3D tuning page (not running: started with --headless)"
    )
    page = (STATIC / "index.html").read_text()
    return page.replace("{{viewer}}", viewer).replace("{{terms}}", "\n".join(sections))


def _exit_with_parent(parent: int) -> None:
    """A worker's initializer: it ends when the app does, even an app killed with SIGKILL."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(0)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _new_workers() -> concurrent.futures.ProcessPoolExecutor:
    return concurrent.futures.ProcessPoolExecutor(
        max_workers=1,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_exit_with_parent,
        initargs=(os.getpid(),),
    )


def create_api(
    session: Session,
    loop: ControlLoop | LiveLoop,
    token: str | None = None,
    on_start: Callable[[], None] | None = None,
    on_stop: Callable[[], None] | None = None,
    viewer_url: str | None = None,
    limits: Limits | None = None,
    origins: OriginPolicy | None = None,
    max_run_periods: int = MAX_RUN_PERIODS,
    tuner: Tuner | None = None,
) -> FastAPI:
    """The FastAPI application acting on ``session``.

    Args:
        session: the live session.
        loop: the control loop; started and stopped with the application.
        token: when given, every request needs it (:class:`TokenCheck`): ``/api`` answers 401
            without it, pages 401 with a form asking for it.
        on_start, on_stop: start and stop the Viser view alongside.
        viewer_url: the 3D page's address, for the landing page.
        limits: body size and per-client write rate (default: :class:`app.limits.Limits`).
        origins: which browser origins may write and stream (default: loopback only).
        max_run_periods: the longest offline run ``POST /api/run`` takes [periods].
        tuner: the studies of the live scene (``POST /api/tune``), shared with the Tune panel.
    """
    tuner = tuner or Tuner(session)
    limits = limits or Limits()
    origins = origins or OriginPolicy()
    pool = {"workers": _new_workers(), "pending": 0}
    feed = StateFeed(session.state, STREAM_HZ, MAX_STREAMS)

    @asynccontextmanager
    async def lifespan(_: FastAPI):
        loop.start()
        if on_start:
            on_start()
        try:
            yield
        finally:
            if on_stop:
                on_stop()
            loop.stop()
            tuner.stop_all()
            await feed.stop()
            pool["workers"].shutdown(wait=False, cancel_futures=True)

    check = TokenCheck(token)
    api = FastAPIOffline(  # a FastAPI whose /docs and /redoc load their files from this server
        title="Cobot IK Studio",
        version="0.1.0",
        lifespan=lifespan,
        description="Drive the live QP inverse-kinematics session: weights, obstacles, the human, runs.",
        default_response_class=StrictJSONResponse,
        swagger_ui_parameters={"validatorUrl": None},  # no badge fetched from swagger.io
    )

    @api.middleware("http")
    async def check_token_and_origin(request: Request, call_next):
        if not request.url.path.startswith("/api"):  # pages, /docs, /openapi.json, /static
            refusal = check.page_gate(request.url.path, request.url.query, request.headers)
            if refusal is not None:
                return Response(refusal.body, refusal.status, refusal.headers)
        else:
            if not check.allows(request.headers):
                return JSONResponse({"detail": "missing or wrong bearer token"}, status_code=401)
            if request.method in WRITE_METHODS and not origins.allows(
                request.headers.get("origin"), request.headers.get("host")
            ):
                return JSONResponse(
                    {"detail": f"writes from a page at {request.headers.get('origin')!r} are not allowed"},
                    status_code=403,
                )
        return await call_next(request)

    api.add_middleware(RateLimit, rate=limits.rate, burst=limits.burst)
    api.add_middleware(BodySizeLimit, max_bytes=limits.max_body_bytes)

    @api.exception_handler(RequestValidationError)
    async def invalid_body(_: Request, error: RequestValidationError):
        # FastAPI's own handler echoes the input, which cannot be JSON when it is NaN.
        details = [{"loc": list(e["loc"]), "msg": e["msg"], "type": e["type"]} for e in error.errors()]
        return JSONResponse({"detail": details}, status_code=422)

    @api.exception_handler(ScenarioError)
    async def bad_input(_: Request, error: ScenarioError):
        return JSONResponse(
            {"detail": [{"loc": error.field.split(".") if error.field else [], "msg": str(error)}]}, status_code=422
        )

    @api.exception_handler(UnknownIdError)
    async def unknown_id(_: Request, error: UnknownIdError):
        return JSONResponse({"detail": str(error)}, status_code=404)

    @api.exception_handler(CobotError)
    async def refused(_: Request, error: CobotError):
        return JSONResponse({"detail": str(error)}, status_code=422)

    @api.exception_handler(Exception)
    async def bug(_: Request, error: Exception):
        # A last resort: the tests fuzz every route so that this never runs.
        logger.error("request failed", exc_info=error)
        session.fault("api")
        return JSONResponse({"detail": f"internal error: {type(error).__name__}"}, status_code=500)

    @api.get("/api/health", responses=READ_RESPONSES)
    def health(
        window: Annotated[float, Query(ge=1.0, le=60.0, description="the jitter statistics' window [s]")] = 10.0,
    ) -> dict[str, Any]:
        """Which loop runs (``compiled`` or ``python``), its rate and period jitter, missed periods,
        ``fallback_periods`` (periods since start whose status was a fallback), ``protective_stops``
        (periods whose status was ``protective_stop``) and ``tracker_rejected`` (joint measurements
        the person's estimate refused)."""
        stats = {
            **loop.stats(window),
            "fallback_periods": session.fallback_periods,
            "protective_stops": session.protective_stops,
            "tracker_rejected": session.tracker_rejected,
        }
        return {"status": "ok" if loop.alive else "stopped", **stats}

    @api.get("/api/state", responses=READ_RESPONSES)
    def state() -> dict[str, Any]:
        return session.state()

    @api.get("/api/params", responses=READ_RESPONSES)
    def get_params() -> dict[str, Any]:
        return session.params()

    @api.patch("/api/params", responses=WRITE_RESPONSES)
    def patch_params(body: ParamsPatch) -> dict[str, Any]:
        return session.patch_params(without_none(body))

    @api.get("/api/obstacles", responses=READ_RESPONSES)
    def get_obstacles() -> list[dict]:
        return session.obstacle_list()

    @api.post("/api/obstacles", status_code=201, responses=WRITE_RESPONSES)
    def post_obstacle(body: ObstacleBody) -> Created:
        return Created(id=session.add_obstacle(without_none(body)))

    @api.put("/api/obstacles/{obstacle_id}", responses={**WRITE_RESPONSES, 404: _error("no such obstacle")})
    def put_obstacle(obstacle_id: ObstacleIdPath, body: ObstacleBody) -> dict:
        return session.update_obstacle(obstacle_id, without_none(body))

    @api.delete(
        "/api/obstacles/{obstacle_id}", status_code=204, responses={**WRITE_RESPONSES, 404: _error("no such obstacle")}
    )
    def delete_obstacle(obstacle_id: ObstacleIdPath) -> None:
        session.remove_obstacle(obstacle_id)

    @api.get("/api/human", responses=READ_RESPONSES)
    def get_human() -> dict:
        """The person as last given and, while a tracker's bodies feed it, ``estimate``."""
        return session.human_data()

    @api.put("/api/human", responses=WRITE_RESPONSES)
    def put_human(body: HumanBody) -> dict:
        return session.set_human(body.eye, body.gaze, body.timeout, body.body, body.radii, body.t)

    @api.post("/api/control", responses=WRITE_RESPONSES)
    def control(body: ControlBody) -> dict[str, Any]:
        if body.loop_mode:
            session.set_loop_mode(body.loop_mode)
        session.control(body.action)
        return session.state()

    def scenario_of(body: dict[str, Any]) -> scenario.Scenario:
        """A shipped scenario by ``{"name": …}`` (404 if unknown), or a full scenario body."""
        if depth(body, MAX_BODY_DEPTH) > MAX_BODY_DEPTH:
            raise ScenarioError("", f"a scenario nests at most {MAX_BODY_DEPTH} levels of lists and objects")
        if set(body) != {"name"}:
            return scenario.validate(body)  # positions bounded there, for offline runs too
        try:
            name = ScenarioName.model_validate(body).name
        except ValidationError as error:  # answered as FastAPI answers an invalid body: 422
            raise RequestValidationError([{**e, "loc": ("body", *e["loc"])} for e in error.errors()]) from None
        if name not in scenario.shipped():
            raise UnknownIdError(f"no shipped scenario {name!r}; shipped: {', '.join(scenario.shipped())}")
        return scenario.read(name)

    @api.post(
        "/api/scenario",
        responses={**WRITE_RESPONSES, 404: _error("no such shipped scenario")},
        openapi_extra=SCENARIO_OPENAPI,
    )
    def load_scenario(body: ScenarioBody) -> dict[str, Any]:
        session.load(scenario_of(body))
        return session.state()

    @api.post(
        "/api/run",
        responses={**WRITE_RESPONSES, 404: _error("no such shipped scenario")},
        openapi_extra=SCENARIO_OPENAPI,
    )
    async def run(body: ScenarioBody) -> dict[str, Any]:
        data = (await run_in_threadpool(scenario_of, body)).data
        periods = data["trajectory"]["duration"] / data["dt"]
        if periods > max_run_periods:
            raise ScenarioError(
                "trajectory.duration",
                f"an API run is limited to {max_run_periods} periods (got {periods:.0f}); use python -m solver run",
            )
        if pool["pending"] >= MAX_PENDING_RUNS:
            return JSONResponse(
                {"detail": f"{MAX_PENDING_RUNS} offline runs are under way; retry later"},
                status_code=429,
                headers={"Retry-After": "2"},
            )
        pool["pending"] += 1
        try:
            for attempt in (1, 2):
                workers = pool["workers"]
                try:
                    return await asyncio.get_running_loop().run_in_executor(workers, _offline_run, data)
                except BrokenProcessPool:  # the worker died (killed, out of memory): a new one, once
                    if pool["workers"] is workers:
                        pool["workers"] = _new_workers()
                    if attempt == 2:
                        raise
        finally:
            pool["pending"] -= 1

    @api.post("/api/tune", status_code=201)
    def start_tune(body: TuneBody) -> Created:
        """Starts a small study of the current scene's weights in the background."""
        return Created(id=tuner.start(body.trials).id)

    @api.get("/api/tune/{job_id}", responses=READ_RESPONSES)
    def tune_status(job_id: str) -> dict[str, Any]:
        """Progress, Pareto front and pick; each point's ``patch`` is a PATCH /api/params body."""
        return tuner.get(job_id).status()

    @api.get("/api/history", responses=READ_RESPONSES)
    def history(seconds: float = Query(10.0, gt=0, le=60, allow_inf_nan=False)) -> dict[str, list]:
        return session.recent(seconds)

    @api.websocket("/api/stream")
    async def stream(websocket: WebSocket):
        """State messages at STREAM_HZ, from the one shared feed; refusals close with a code and reason."""
        await websocket.accept()
        if not check.allows(websocket.headers, websocket.query_params):
            await websocket.close(code=1008, reason="missing or wrong token")
            return
        if not origins.allows(websocket.headers.get("origin"), websocket.headers.get("host")):
            await websocket.close(code=1008, reason="foreign Origin")
            return
        if not feed.join():
            await websocket.close(code=1013, reason=f"{MAX_STREAMS} stream clients already; try again later")
            return
        try:
            sequence = 0
            while True:
                sequence, text = await feed.next(sequence)
                await websocket.send_text(text)
        except Exception:  # the client went away (or its connection broke): end its stream only
            return
        finally:
            feed.leave()

    def tracker_update(text: str | bytes) -> dict | None:
        """One tracker message into the session; None, or the error answer naming the field."""
        if len(text) > limits.max_body_bytes:
            return {"detail": [{"loc": [], "msg": f"a message is at most {limits.max_body_bytes} bytes"}]}
        try:
            body = HumanBody.model_validate_json(text)
        except ValidationError as error:
            details = [{"loc": list(e["loc"]), "msg": e["msg"]} for e in error.errors(include_input=False)]
            return {"detail": details}
        try:
            session.set_human(body.eye, body.gaze, body.timeout, body.body, body.radii, body.t)
        except ScenarioError as error:
            return {"detail": [{"loc": error.field.split(".") if error.field else [], "msg": str(error)}]}
        return None

    @api.websocket("/api/tracker")
    async def tracker(websocket: WebSocket):
        """A tracker's stream: each message a ``PUT /api/human`` body with an optional ``t``;
        answered only on error. Without the token or from a foreign page: refused at the handshake."""
        allowed = check.allows(websocket.headers, websocket.query_params) and origins.allows(
            websocket.headers.get("origin"), websocket.headers.get("host")
        )
        if not allowed:
            await websocket.close(code=1008)  # before accept: the handshake gets 403
            return
        await websocket.accept()
        try:
            while True:
                message = await websocket.receive()
                if message["type"] == "websocket.disconnect":
                    return
                text = message.get("text")
                if text is None:
                    text = message.get("bytes") or b""
                answer = await run_in_threadpool(tracker_update, text)
                if answer is not None:
                    await websocket.send_text(json.dumps(finite(answer)))
        except Exception:  # the tracker went away (or its connection broke)
            return

    @api.get("/", include_in_schema=False)
    def landing() -> HTMLResponse:
        return HTMLResponse(landing_page(viewer_url))

    api.mount("/static", StaticFiles(directory=STATIC), name="static")
    return api
