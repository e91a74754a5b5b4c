"""The API's checks in front of every route: the token (401) and the ``Origin`` of browser pages (403).

A request to ``/api`` needs the token when one is set (:class:`app.token_check.TokenCheck`), and a
write (POST, PUT, PATCH, DELETE) from a browser page an allowed ``Origin``
(:class:`app.origin.OriginPolicy`); any other path (a page: ``/``, ``/docs``, ``/openapi.json``,
``/static``) goes through the token's page gate, which answers a form asking for it. A websocket,
whatever its path, needs both the token (header, cookie or ``?token=``) and an allowed ``Origin``,
and is refused at its handshake: closed before it is accepted, so the client's handshake gets 403
and nothing is sent to it or taken from it.
"""

from __future__ import annotations

from fastapi.responses import JSONResponse, Response
from starlette.requests import Request
from starlette.types import ASGIApp, Receive, Scope, Send
from starlette.websockets import WebSocket

from app.api.limits import WRITE_METHODS
from app.origin import OriginPolicy
from app.token_check import TokenCheck


class Security:
    """ASGI middleware: :class:`TokenCheck` and :class:`OriginPolicy` on every request and websocket."""

    def __init__(self, app: ASGIApp, check: TokenCheck, origins: OriginPolicy):
        self.app, self.check, self.origins = app, check, origins

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "websocket":
            websocket = WebSocket(scope, receive, send)
            allowed = self.check.allows(websocket.headers, websocket.query_params) and self.origins.allows(
                websocket.headers.get("origin"), websocket.headers.get("host")
            )
            if not allowed:
                await websocket.close(code=1008)  # before accept: the handshake gets 403
                return
        elif scope["type"] == "http":
            refusal = self._refusal(Request(scope))
            if refusal is not None:
                await refusal(scope, receive, send)
                return
        await self.app(scope, receive, send)

    def _refusal(self, request: Request) -> Response | None:
        """The response instead of ``request``, or None to let it through."""
        if not request.url.path.startswith("/api"):  # pages, /docs, /openapi.json, /static
            refusal = self.check.page_gate(request.url.path, request.url.query, request.headers)
            return None if refusal is None else Response(refusal.body, refusal.status, refusal.headers)
        if not self.check.allows(request.headers):
            return JSONResponse({"detail": "missing or wrong bearer token"}, status_code=401)
        if request.method in WRITE_METHODS and not self.origins.allows(
            request.headers.get("origin"), request.headers.get("host")
        ):
            return JSONResponse(
                {"detail": f"writes from a page at {request.headers.get('origin')!r} are not allowed"},
                status_code=403,
            )
        return None
