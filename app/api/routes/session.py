"""The live session's routes: health, state, tuning parameters, control, the plant and history."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query

from app.api.context import Context
from app.api.errors import READ_RESPONSES, WRITE_RESPONSES
from app.api.schemas import ControlBody, ParamsPatch, PlantBody, without_none

router = APIRouter()


@router.get("/api/health", responses=READ_RESPONSES)
def health(
    context: Context,
    window: Annotated[float, Query(ge=1.0, le=60.0, description="the jitter statistics' window [s]")] = 10.0,
) -> dict[str, Any]:
    """Which loop runs (``compiled`` or ``python``), its rate and period jitter, missed periods,
    ``fallback_periods`` (periods since start whose status was a fallback), ``protective_stops``
    (periods whose status was ``protective_stop``) and ``tracker_rejected`` (joint measurements
    the person's estimate refused)."""
    session, loop = context.session, context.loop
    stats = {
        **loop.stats(window),
        "fallback_periods": session.fallback_periods,
        "protective_stops": session.protective_stops,
        "tracker_rejected": session.tracker_rejected,
    }
    return {"status": "ok" if loop.alive else "stopped", **stats}


@router.get("/api/state", responses=READ_RESPONSES)
def state(context: Context) -> dict[str, Any]:
    return context.session.state()


@router.get("/api/params", responses=READ_RESPONSES)
def get_params(context: Context) -> dict[str, Any]:
    return context.session.params()


@router.patch("/api/params", responses=WRITE_RESPONSES)
def patch_params(body: ParamsPatch, context: Context) -> dict[str, Any]:
    return context.session.patch_params(without_none(body))


@router.post("/api/control", responses=WRITE_RESPONSES)
def control(body: ControlBody, context: Context) -> dict[str, Any]:
    session = context.session
    if body.loop_mode:
        session.set_loop_mode(body.loop_mode)
    session.control(body.action)
    return session.state()


@router.put("/api/plant", responses=WRITE_RESPONSES)
def put_plant(body: PlantBody, context: Context) -> dict[str, Any]:
    """Switches what the commands drive: ``kinematic`` or ``mujoco`` (a simulated arm, starting
    at rest where the arm is); the state's ``plant``."""
    session = context.session
    session.set_plant(body.kind)
    return session.plant_state()


@router.get("/api/history", responses=READ_RESPONSES)
def history(context: Context, seconds: float = Query(10.0, gt=0, le=60, allow_inf_nan=False)) -> dict[str, list]:
    return context.session.recent(seconds)
