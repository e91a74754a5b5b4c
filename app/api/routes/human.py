"""The person's routes: ``GET`` and ``PUT /api/human``, and a tracker's websocket ``/api/tracker``."""

from __future__ import annotations

import json

from fastapi import APIRouter, WebSocket
from fastapi.concurrency import run_in_threadpool
from pydantic import ValidationError

from app.api.context import ApiContext, Context
from app.api.errors import READ_RESPONSES, WRITE_RESPONSES, scenario_error_detail
from app.api.schemas import HumanBody
from app.api.strict_json import finite
from solver.errors import ScenarioError

router = APIRouter()


@router.get("/api/human", responses=READ_RESPONSES)
def get_human(context: Context) -> dict:
    """The person as last given and, while a tracker's bodies feed it, ``estimate``."""
    return context.session.human_data()


@router.put("/api/human", responses=WRITE_RESPONSES)
def put_human(body: HumanBody, context: Context) -> dict:
    return context.session.set_human(body.eye, body.gaze, body.timeout, body.body, body.radii, body.t)


def tracker_update(context: ApiContext, text: str | bytes) -> dict | None:
    """One tracker message into the session; None, or the error answer naming the field."""
    limit = context.limits.max_body_bytes
    if len(text) > limit:
        return {"detail": [{"loc": [], "msg": f"a message is at most {limit} bytes"}]}
    try:
        body = HumanBody.model_validate_json(text)
    except ValidationError as error:
        details = [{"loc": list(e["loc"]), "msg": e["msg"]} for e in error.errors(include_input=False)]
        return {"detail": details}
    try:
        context.session.set_human(body.eye, body.gaze, body.timeout, body.body, body.radii, body.t)
    except ScenarioError as error:
        return {"detail": scenario_error_detail(error)}
    return None


@router.websocket("/api/tracker")
async def tracker(websocket: WebSocket, context: Context):
    """A tracker's stream: each message a ``PUT /api/human`` body with an optional ``t``;
    answered only on error. Without the token or from a foreign page it never gets here: refused
    at the handshake (app/api/security.py)."""
    await websocket.accept()
    try:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return
            text = message.get("text")
            if text is None:
                text = message.get("bytes") or b""
            answer = await run_in_threadpool(tracker_update, context, text)
            if answer is not None:
                await websocket.send_text(json.dumps(finite(answer)))
    except Exception:  # the tracker went away (or its connection broke)
        return
