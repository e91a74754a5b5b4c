"""Scenarios taken as a body (``{"name": SHIPPED}`` or a whole scenario): loaded into the live
session (``POST /api/scenario``) or run offline (``POST /api/run``)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Body
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import ValidationError

from app.api.context import Context
from app.api.errors import WRITE_RESPONSES, error_response
from app.api.offline_runs import MAX_PENDING_RUNS
from app.api.schemas import ScenarioName, depth, scenario_body_schema
from solver import scenario
from solver.errors import ScenarioError, UnknownIdError

router = APIRouter()
ScenarioBody = Annotated[dict[str, Any], Body(description="{'name': a shipped scenario} or a whole scenario")]
SCENARIO_OPENAPI = {
    "requestBody": {"content": {"application/json": {"schema": scenario_body_schema(), "example": {"name": "s4-gaze"}}}}
}
RESPONSES = {**WRITE_RESPONSES, 404: error_response("no such shipped scenario")}
MAX_BODY_DEPTH = 32  # nesting of a scenario body (lists and objects)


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


@router.post("/api/scenario", responses=RESPONSES, openapi_extra=SCENARIO_OPENAPI)
def load_scenario(body: ScenarioBody, context: Context) -> dict[str, Any]:
    context.session.load(scenario_of(body))
    return context.session.state()


@router.post("/api/run", responses=RESPONSES, openapi_extra=SCENARIO_OPENAPI)
async def run(body: ScenarioBody, context: Context) -> dict[str, Any]:
    data = (await run_in_threadpool(scenario_of, body)).data
    periods = data["trajectory"]["duration"] / data["dt"]
    runs = context.runs
    if periods > runs.max_periods:
        raise ScenarioError(
            "trajectory.duration",
            f"an API run is limited to {runs.max_periods} periods (got {periods:.0f}); use python -m solver run",
        )
    if runs.busy:
        return JSONResponse(
            {"detail": f"{MAX_PENDING_RUNS} offline runs are under way; retry later"},
            status_code=429,
            headers={"Retry-After": "2"},
        )
    return await runs.run(data)
