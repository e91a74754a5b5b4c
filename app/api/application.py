"""The FastAPI application on the live session: its middleware, error answers and routers.

In front of the routes, outermost first: the body size limit (413), the per-client write
rate (429, :mod:`app.api.limits`), then the token (401) and the ``Origin`` of browser pages
(403, :mod:`app.api.security`): with a token set, on every path and every websocket. Every
response is strict JSON; no input reaches a 5xx. ``/docs`` (Swagger UI) and ``/redoc`` load
their files from this server (the ``fastapi-offline`` package), so they work offline.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline

from app.api.context import ApiContext
from app.api.errors import add_error_handlers
from app.api.limits import BodySizeLimit, Limits, RateLimit
from app.api.offline_runs import MAX_RUN_PERIODS, OfflineRuns
from app.api.routes import ROUTERS
from app.api.routes.landing import STATIC
from app.api.security import Security
from app.api.state_feed import StateFeed
from app.api.strict_json import StrictJSONResponse
from app.loop import ControlLoop
from app.origin import OriginPolicy
from app.session import Session
from app.switching_loop import SwitchingLoop
from app.token_check import TokenCheck
from app.tuning import Tuner


def create_api(
    session: Session,
    loop: ControlLoop | SwitchingLoop,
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
        token: when given, every request needs it (:class:`app.token_check.TokenCheck`): ``/api``
            answers 401 without it, pages 401 with a form asking for it, websockets 403 at
            their handshake.
        on_start, on_stop: start and stop the Viser view alongside.
        viewer_url: the 3D page's address, for the landing page.
        limits: body size and per-client write rate (default: :class:`app.api.limits.Limits`).
        origins: which browser origins may write and stream (default: loopback only).
        max_run_periods: the longest offline run ``POST /api/run`` takes [periods].
        tuner: the studies of the live scene (``POST /api/tune``), shared with the Tune panel.
    """
    limits = limits or Limits()
    context = ApiContext(
        session=session,
        loop=loop,
        tuner=tuner or Tuner(session),
        feed=StateFeed(session.state),
        runs=OfflineRuns(max_run_periods),
        limits=limits,
        viewer_url=viewer_url,
    )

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
            context.tuner.stop_all()
            await context.feed.stop()
            context.runs.shutdown()

    api = FastAPIOffline(  # a FastAPI whose /docs and /redoc load their files from this server
        title="Cobot IK Studio",
        version="0.1.0",
        lifespan=lifespan,
        description="Drive the live QP inverse-kinematics session: weights, obstacles, the human, runs.",
        default_response_class=StrictJSONResponse,
        swagger_ui_parameters={"validatorUrl": None},  # no badge fetched from swagger.io
    )
    api.state.context = context
    api.add_middleware(Security, check=TokenCheck(token), origins=origins or OriginPolicy())
    api.add_middleware(RateLimit, rate=limits.rate, burst=limits.burst)
    api.add_middleware(BodySizeLimit, max_bytes=limits.max_body_bytes)
    add_error_handlers(api)
    for router in ROUTERS:
        api.include_router(router)
    api.mount("/static", StaticFiles(directory=STATIC), name="static")
    return api
