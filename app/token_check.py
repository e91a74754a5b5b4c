"""The app's one token check, for every port it opens: the API's and the 3D page's.

With ``--token`` (or ``COBOT_TOKEN``) no port sends anything to, or takes anything from, a
client that has not shown the token (docs/api.md, Security).
"""

from __future__ import annotations

import hmac
import html
from collections.abc import Mapping
from dataclasses import dataclass
from urllib.parse import parse_qsl, quote, unquote, urlencode

from starlette.requests import cookie_parser

TOKEN_COOKIE = "cobot_token"  # HttpOnly; browsers send it to every port of the host (cookies ignore ports)
LOGIN_PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>Cobot IK Studio: token needed</title></head>
<body><h1>Cobot IK Studio</h1><p>This page needs the token the app was started with
(<code>--token</code> or <code>COBOT_TOKEN</code>); the link printed at start-up carries it.</p>
<form method="get" action="{action}"><label>Token <input name="token" type="password" autofocus></label>
<button>Open</button></form></body></html>
"""


@dataclass(frozen=True)
class Refusal:
    """The response that replaces a request without the token: a status, its headers and body."""

    status: int
    headers: dict[str, str]
    body: bytes = b""


class TokenCheck:
    """The app's one token check, for every port it opens (the API and the 3D page).

    A request carries the token as ``Authorization: Bearer TOKEN`` (scripts, trackers), as the
    HttpOnly cookie :data:`TOKEN_COOKIE` (a browser, once it opened a page with ``?token=TOKEN``),
    or, for a websocket, as ``?token=TOKEN``. Every comparison is one
    :func:`hmac.compare_digest` of a whole ``Bearer …`` string, so timing tells nothing about
    the token. Without a token everything is allowed.
    """

    def __init__(self, token: str | None):
        self.token = token

    @property
    def required(self) -> bool:
        return self.token is not None

    def header_ok(self, header: str | None) -> bool:
        """``header`` is exactly ``Bearer TOKEN`` (constant-time comparison of the whole header)."""
        return self.token is None or hmac.compare_digest((header or "").encode(), f"Bearer {self.token}".encode())

    def token_ok(self, value: str | None) -> bool:
        """A bare token (a cookie's, a query's) is exactly TOKEN, through the same comparison."""
        return self.token is None or (value is not None and self.header_ok(f"Bearer {value}"))

    def allows(self, headers: Mapping[str, str], query: Mapping[str, str] | None = None) -> bool:
        """The ``Authorization`` header or the cookie, or (when ``query`` is given) ``?token=``, matches."""
        if self.token is None:
            return True
        cookie = cookie_parser(headers.get("cookie") or "").get(TOKEN_COOKIE)
        return (
            self.header_ok(headers.get("authorization"))
            or self.token_ok(None if cookie is None else unquote(cookie))
            or (query is not None and self.token_ok(query.get("token")))
        )

    def page_gate(self, path: str, query: str, headers: Mapping[str, str]) -> Refusal | None:
        """For a page (any plain GET): None to let it through, else the response instead of it.

        A valid ``?token=`` gets a 303 to the same address without it that sets the cookie, so
        the token leaves the address bar and the page's own requests (its websocket included)
        carry the cookie. A request without the token gets 401 and a small form asking for it,
        nothing of the page.
        """
        if self.token is None:
            return None
        params = parse_qsl(query, keep_blank_values=True)
        given = [value for key, value in params if key == "token"]
        path = "/" + path.lstrip("/")  # never "//host": the redirect stays on this server
        if given and self.token_ok(given[-1]):
            rest = urlencode([(key, value) for key, value in params if key != "token"])
            cookie = f"{TOKEN_COOKIE}={quote(self.token, safe='')}; Path=/; HttpOnly; SameSite=Strict"
            location = path + (f"?{rest}" if rest else "")
            return Refusal(303, {"Location": location, "Set-Cookie": cookie, "Cache-Control": "no-store"})
        if self.allows(headers):
            return None
        body = LOGIN_PAGE.replace("{action}", html.escape(path)).encode()
        return Refusal(
            401,
            {"Content-Type": "text/html; charset=utf-8", "Cache-Control": "no-store", "WWW-Authenticate": "Bearer"},
            body,
        )
