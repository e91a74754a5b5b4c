"""How the API answers an error: the exception family's status codes, and their OpenAPI docs.

``ScenarioError`` (bad input, naming the field) is 422, ``UnknownIdError`` 404, any other
``CobotError`` 422, an invalid body or query 422 naming the field (without echoing the input,
which cannot be JSON when it is NaN), and anything else a 500 counted in the session's faults.
"""

from __future__ import annotations

import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from solver.errors import CobotError, ScenarioError, UnknownIdError

logger = logging.getLogger(__name__)


def error_response(description: str, detail: Any = None) -> dict:
    """An OpenAPI response of ``description``, its example body ``{"detail": detail}``."""
    example = {"detail": description if detail is None else detail}
    return {"description": description, "content": {"application/json": {"example": example}}}


READ_RESPONSES: dict[int | str, dict] = {401: error_response("missing or wrong token (only with --token)")}
WRITE_RESPONSES: dict[int | str, dict] = {
    **READ_RESPONSES,
    403: error_response("a browser page from a foreign Origin"),
    413: error_response("request body over the size limit"),
    422: error_response(
        "bad input, naming the field; nothing changed",
        [{"loc": ["collision", "d_s"], "msg": "collision.d_s must be below collision.d_i (got d_s=0.2, d_i=0.15)"}],
    ),
    429: error_response("too many write requests from this address; see Retry-After [s]"),
}


def scenario_error_detail(error: ScenarioError) -> list[dict]:
    """A ScenarioError as a 422's ``detail``: its field as the location."""
    return [{"loc": error.field.split(".") if error.field else [], "msg": str(error)}]


def add_error_handlers(api: FastAPI) -> None:
    """Answers each error of the family with its status code (the module's docstring)."""

    @api.exception_handler(RequestValidationError)
    async def invalid_body(_: Request, error: RequestValidationError):
        # FastAPI's own handler echoes the input, which cannot be JSON when it is NaN.
        details = [{"loc": list(e["loc"]), "msg": e["msg"], "type": e["type"]} for e in error.errors()]
        return JSONResponse({"detail": details}, status_code=422)

    @api.exception_handler(ScenarioError)
    async def bad_input(_: Request, error: ScenarioError):
        return JSONResponse({"detail": scenario_error_detail(error)}, status_code=422)

    @api.exception_handler(UnknownIdError)
    async def unknown_id(_: Request, error: UnknownIdError):
        return JSONResponse({"detail": str(error)}, status_code=404)

    @api.exception_handler(CobotError)
    async def refused(_: Request, error: CobotError):
        return JSONResponse({"detail": str(error)}, status_code=422)

    @api.exception_handler(Exception)
    async def bug(request: Request, error: Exception):
        # A last resort: the tests fuzz every route so that this never runs.
        logger.error("request failed", exc_info=error)
        request.app.state.context.session.fault("api")
        return JSONResponse({"detail": f"internal error: {type(error).__name__}"}, status_code=500)
