"""Studies of the live scene's weights: ``POST /api/tune`` starts one, ``GET /api/tune/{id}`` follows it."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from app.api.context import Context
from app.api.errors import READ_RESPONSES
from app.api.schemas import Created, TuneBody

router = APIRouter()


@router.post("/api/tune", status_code=201)
def start_tune(body: TuneBody, context: Context) -> Created:
    """Starts a small study of the current scene's weights in the background."""
    return Created(id=context.tuner.start(body.trials).id)


@router.get("/api/tune/{job_id}", responses=READ_RESPONSES)
def tune_status(job_id: str, context: Context) -> dict[str, Any]:
    """Progress, Pareto front and pick; each point's ``patch`` is a PATCH /api/params body."""
    return context.tuner.get(job_id).status()
