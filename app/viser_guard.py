"""The 3D page behind the token and the origin check: both run in Viser's own request hook.

Viser serves its page and its websocket on one port with the ``websockets`` server, and passes
it one ``process_request`` hook (``viser/infra/_infra.py``) that sees every request, a page, a
file or a websocket upgrade, before anything is sent. With a token, :func:`start_viser` puts
the API's :class:`~app.token_check.TokenCheck` in front of that hook: a request without the token gets
401 (a websocket upgrade is refused at its handshake, so no scene message is ever sent), a valid
``?token=`` on a page gets the cookie and a redirect, and a request with the cookie (the page's
websocket carries it) reaches Viser as before. No second port, no proxy. With or without a
token, a websocket opened by a page of a foreign origin (:class:`~app.origin.OriginPolicy`, as
for the API's stream) is refused with 403 at its handshake: any site the user visits could
otherwise drive the session through the loopback port.
"""

from __future__ import annotations

import http
import threading
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING
from urllib.parse import parse_qsl

import websockets.asyncio.server
from websockets.datastructures import Headers
from websockets.http11 import Request, Response

from app.origin import OriginPolicy
from app.token_check import Refusal, TokenCheck

if TYPE_CHECKING:
    import viser

ProcessRequest = Callable[
    [websockets.asyncio.server.ServerConnection, Request], Response | None | Awaitable[Response | None]
]
_PATCHING = threading.Lock()  # one Viser server at a time is started with the check


def guarded(check: TokenCheck, origins: OriginPolicy, inner: ProcessRequest | None) -> ProcessRequest:
    """``inner`` (Viser's page server) behind ``check`` and ``origins``: what a request without
    the token, or a websocket from a foreign page, gets instead."""

    def process_request(connection: websockets.asyncio.server.ServerConnection, request: Request):
        path, _, query = request.path.partition("?")
        if request.headers.get("Upgrade", "").lower() == "websocket":
            text = {"Content-Type": "text/plain; charset=utf-8"}
            if not origins.allows(request.headers.get("Origin"), request.headers.get("Host")):
                refusal = Refusal(403, text, b"websockets from this page's origin are not allowed\n")
            elif not check.allows(request.headers, dict(parse_qsl(query, keep_blank_values=True))):
                refusal = Refusal(401, text, b"missing or wrong token\n")
            else:
                refusal = None
        else:
            refusal = check.page_gate(path, query, request.headers)
        if refusal is not None:
            headers = Headers(refusal.headers)
            headers["Content-Length"] = str(len(refusal.body))
            headers["Connection"] = "close"
            return Response(refusal.status, http.HTTPStatus(refusal.status).phrase, headers, refusal.body)
        return None if inner is None else inner(connection, request)

    return process_request


def start_viser(host: str, port: int, check: TokenCheck, origins: OriginPolicy) -> viser.ViserServer:
    """A started Viser server on ``host:port`` that checks every request it takes first.

    Viser builds its server inside its own thread, so the check is added where it calls
    ``websockets.asyncio.server.serve`` while this function starts it (Viser returns only once
    its socket is bound), and the module is restored at once.

    Raises:
        RuntimeError: this Viser did not start its server through that call, so its port would be
            open without the token (the server is stopped first).
    """
    import viser

    original = websockets.asyncio.server.serve
    calls = []

    def serve(handler, *args, process_request: ProcessRequest | None = None, **kwargs):
        calls.append(process_request)
        return original(handler, *args, process_request=guarded(check, origins, process_request), **kwargs)

    with _PATCHING:
        websockets.asyncio.server.serve = serve
        try:
            server = viser.ViserServer(host=host, port=port, verbose=False)
        finally:
            websockets.asyncio.server.serve = original
    if not calls:
        server.stop()
        raise RuntimeError("Viser's server did not start through websockets' serve(); the 3D page cannot be guarded")
    return server
