"""The HTTP and WebSocket API on the live session (API.md)."""

from __future__ import annotations

import asyncio
import concurrent.futures
import hmac
import html
import multiprocessing
from collections.abc import Callable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Annotated, Any

from fastapi import Body, FastAPI, Query, Request, WebSocket, WebSocketDisconnect
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles

from app.loop import ControlLoop
from app.schemas import ControlBody, Created, HumanBody, ObstacleBody, ParamsPatch, ScenarioName, without_none
from app.session import Session
from solver import runner, scenario
from solver.errors import ScenarioError, UnknownIdError
from solver.terms import TERM_CLASSES

STATIC = Path(__file__).resolve().parent.parent / "static"
STREAM_HZ = 30.0
ScenarioBody = Annotated[dict[str, Any], Body(description="{'name': a shipped scenario} or a scenario (SCENARIO.md)")]
MAX_RUN_PERIODS = 12_000  # an offline run through the API: at most 2 min of trajectory at 100 Hz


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


def create_api(
    session: Session,
    loop: ControlLoop,
    token: str | None = None,
    on_start: Callable[[], None] | None = None,
    on_stop: Callable[[], None] | None = None,
    viewer_url: str | None = None,
) -> FastAPI:
    """The FastAPI application acting on ``session``.

    Args:
        session: the live session.
        loop: the control loop; started and stopped with the application.
        token: when given, every ``/api`` request needs ``Authorization: Bearer TOKEN``.
        on_start, on_stop: start and stop the Viser view alongside.
        viewer_url: the 3D page's address, for the landing page.
    """
    workers = concurrent.futures.ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"))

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
            workers.shutdown(wait=False, cancel_futures=True)

    api = FastAPI(
        title="Cobot IK Studio",
        version="0.1.0",
        lifespan=lifespan,
        description="Drive the live QP inverse-kinematics session: weights, obstacles, the human, runs.",
    )

    def authorized(header: str | None) -> bool:
        return token is None or hmac.compare_digest((header or "").encode(), f"Bearer {token}".encode())

    @api.middleware("http")
    async def check_token(request: Request, call_next):
        if request.url.path.startswith("/api") and not authorized(request.headers.get("authorization")):
            return JSONResponse({"detail": "missing or wrong bearer token"}, status_code=401)
        return await call_next(request)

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

    @api.get("/api/health")
    def health() -> dict[str, Any]:
        return {"status": "ok" if loop.alive else "stopped", **loop.stats()}

    @api.get("/api/state")
    def state() -> dict[str, Any]:
        return session.state()

    @api.get("/api/params")
    def get_params() -> dict[str, Any]:
        return session.params()

    @api.patch("/api/params")
    def patch_params(body: ParamsPatch) -> dict[str, Any]:
        return session.patch_params(without_none(body))

    @api.get("/api/obstacles")
    def get_obstacles() -> list[dict]:
        return session.obstacle_list()

    @api.post("/api/obstacles", status_code=201)
    def post_obstacle(body: ObstacleBody) -> Created:
        return Created(id=session.add_obstacle(without_none(body)))

    @api.put("/api/obstacles/{obstacle_id}")
    def put_obstacle(obstacle_id: str, body: ObstacleBody) -> dict:
        return session.update_obstacle(obstacle_id, without_none(body))

    @api.delete("/api/obstacles/{obstacle_id}", status_code=204)
    def delete_obstacle(obstacle_id: str) -> None:
        session.remove_obstacle(obstacle_id)

    @api.get("/api/human")
    def get_human() -> dict:
        return session.human_pose()

    @api.put("/api/human")
    def put_human(body: HumanBody) -> dict:
        return session.set_human(body.eye, body.gaze)

    @api.post("/api/control")
    def control(body: ControlBody) -> dict[str, Any]:
        if body.loop_mode:
            session.set_loop_mode(body.loop_mode)
        session.control(body.action)
        return session.state()

    def scenario_of(body: dict[str, Any]) -> scenario.Scenario:
        """A shipped scenario by ``{"name": …}`` (404 if unknown), or a full scenario body."""
        if set(body) != {"name"}:
            return scenario.validate(body)
        name = ScenarioName.model_validate(body).name
        if name not in scenario.shipped():
            raise UnknownIdError(f"no shipped scenario {name!r}; shipped: {', '.join(scenario.shipped())}")
        return scenario.read(name)

    @api.post("/api/scenario")
    def load_scenario(body: ScenarioBody):
        session.load(scenario_of(body))
        return session.state()

    @api.post("/api/run")
    async def run(body: ScenarioBody):
        data = scenario_of(body).data
        periods = data["trajectory"]["duration"] / data["dt"]
        if periods > MAX_RUN_PERIODS:
            raise ScenarioError(
                "trajectory.duration",
                f"an API run is limited to {MAX_RUN_PERIODS} periods (got {periods:.0f}); use python -m solver run",
            )
        return await asyncio.get_running_loop().run_in_executor(workers, _offline_run, data)

    @api.get("/api/history")
    def history(seconds: float = Query(10.0, gt=0, le=60, allow_inf_nan=False)) -> dict[str, list]:
        return session.recent(seconds)

    @api.websocket("/api/stream")
    async def stream(websocket: WebSocket):
        if not authorized(
            websocket.headers.get("authorization")
            or (f"Bearer {websocket.query_params['token']}" if "token" in websocket.query_params else None)
        ):
            await websocket.close(code=1008)
            return
        await websocket.accept()
        try:
            while True:
                await websocket.send_json(session.state())
                await asyncio.sleep(1.0 / STREAM_HZ)
        except (WebSocketDisconnect, RuntimeError):
            return

    @api.get("/", include_in_schema=False)
    def landing() -> HTMLResponse:
        return HTMLResponse(landing_page(viewer_url))

    api.mount("/static", StaticFiles(directory=STATIC), name="static")
    return api
