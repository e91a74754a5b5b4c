"""The obstacles' routes: list, add, move or resize, remove."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter
from fastapi import Path as PathParam

from app.api.context import Context
from app.api.errors import READ_RESPONSES, WRITE_RESPONSES, error_response
from app.api.schemas import Created, ObstacleBody, without_none

router = APIRouter()
ObstacleIdPath = Annotated[str, PathParam(min_length=1, max_length=64)]
UNKNOWN = {404: error_response("no such obstacle")}


@router.get("/api/obstacles", responses=READ_RESPONSES)
def get_obstacles(context: Context) -> list[dict]:
    return context.session.obstacle_list()


@router.post("/api/obstacles", status_code=201, responses=WRITE_RESPONSES)
def post_obstacle(body: ObstacleBody, context: Context) -> Created:
    return Created(id=context.session.add_obstacle(without_none(body)))


@router.put("/api/obstacles/{obstacle_id}", responses={**WRITE_RESPONSES, **UNKNOWN})
def put_obstacle(obstacle_id: ObstacleIdPath, body: ObstacleBody, context: Context) -> dict:
    return context.session.update_obstacle(obstacle_id, without_none(body))


@router.delete("/api/obstacles/{obstacle_id}", status_code=204, responses={**WRITE_RESPONSES, **UNKNOWN})
def delete_obstacle(obstacle_id: ObstacleIdPath, context: Context) -> None:
    context.session.remove_obstacle(obstacle_id)
