"""Request limits in front of the API: body size (413) and a per-client write rate (429).

Both are plain ASGI middleware, so they act before FastAPI reads or parses anything: a
body over the limit is refused from its ``Content-Length`` without being read, and a
chunked body is read only up to the limit. Both run on the server's event loop thread,
so they need no lock.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any

Scope = dict[str, Any]
Message = dict[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

WRITE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
MAX_CLIENTS = 4096  # buckets kept before idle (full) ones are dropped


@dataclass(frozen=True)
class Limits:
    """The server's request limits.

    Attributes:
        max_body_bytes: largest request body accepted [bytes]; larger gets 413.
        rate: sustained write requests per second per client address [1/s]; 0 turns the limit off.
        burst: write requests a client may send at once before the rate applies.
    """

    max_body_bytes: int = 256 * 1024
    rate: float = 200.0
    burst: int = 400

    def __post_init__(self) -> None:
        if self.max_body_bytes < 1:
            raise ValueError(f"max_body_bytes must be positive, got {self.max_body_bytes}")
        if not (math.isfinite(self.rate) and self.rate >= 0):
            raise ValueError(f"rate must be a finite number ≥ 0 [1/s], got {self.rate}")
        if self.rate > 0 and self.burst < 1:
            raise ValueError(f"burst must be at least 1 when rate > 0, got {self.burst}")


class TokenBuckets:
    """One token bucket per key: ``burst`` tokens, refilled at ``rate`` per second.

    Args:
        rate: refill rate [tokens/s], > 0.
        burst: bucket size [tokens].
        clock: the time source [s] (monotonic; a test may pass its own).
    """

    def __init__(self, rate: float, burst: int, clock: Callable[[], float] = time.monotonic):
        self.rate, self.burst, self.clock = rate, float(burst), clock
        self._buckets: dict[str, tuple[float, float]] = {}  # key → (tokens, time of that count)

    def take(self, key: str) -> float:
        """Takes one token for ``key``; returns 0 if granted, else the wait until one is there [s]."""
        now = self.clock()
        tokens, then = self._buckets.get(key, (self.burst, now))
        tokens = min(self.burst, tokens + (now - then) * self.rate)
        if tokens >= 1.0:
            self._buckets[key] = (tokens - 1.0, now)
            if len(self._buckets) > MAX_CLIENTS:
                self._forget_full(now)
            return 0.0
        self._buckets[key] = (tokens, now)
        return (1.0 - tokens) / self.rate

    def _forget_full(self, now: float) -> None:
        """Drops the buckets that have refilled: forgetting them changes nothing."""
        full = self.burst / self.rate
        for key in [k for k, (_, then) in self._buckets.items() if now - then >= full]:
            del self._buckets[key]

    def __len__(self) -> int:
        return len(self._buckets)


async def _reply(send: Send, status: int, detail: str, headers: list[tuple[bytes, bytes]] = (), close=False) -> None:
    """A JSON error reply; ``close`` ends the connection (the rest of the body stays unread)."""
    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                *([(b"connection", b"close")] if close else []),
                *headers,
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


class BodySizeLimit:
    """Refuses request bodies over ``max_bytes`` with 413, reading at most ``max_bytes`` of one.

    A declared ``Content-Length`` over the limit is refused before any of the body is read; a
    body without one (chunked) is buffered up to the limit and then handed on whole.
    """

    def __init__(self, app: ASGIApp, max_bytes: int):
        self.app, self.max_bytes = app, max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        too_large = f"request body over {self.max_bytes} bytes"
        length = dict(scope["headers"]).get(b"content-length")
        if length is not None:
            if not length.isdigit():
                await _reply(send, 400, f"bad Content-Length {length[:32].decode(errors='replace')!r}", close=True)
            elif int(length) > self.max_bytes:
                await _reply(send, 413, too_large, close=True)
            else:
                await self.app(scope, receive, send)
            return
        chunks, size = [], 0
        while True:
            message = await receive()
            if message["type"] != "http.request":  # the client went away
                return
            chunks.append(message.get("body", b""))
            size += len(chunks[-1])
            if size > self.max_bytes:
                await _reply(send, 413, too_large, close=True)
                return
            if not message.get("more_body", False):
                break
        body, replayed = b"".join(chunks), False

        async def replay() -> Message:
            nonlocal replayed
            if replayed:
                return await receive()
            replayed = True
            return {"type": "http.request", "body": body, "more_body": False}

        await self.app(scope, replay, send)


class RateLimit:
    """A token bucket per client address on the write routes (POST, PUT, PATCH, DELETE).

    Beyond it a client gets 429 with ``Retry-After`` [s, rounded up]; reads and the
    websocket are not limited here.
    """

    def __init__(self, app: ASGIApp, rate: float, burst: int, clock: Callable[[], float] = time.monotonic):
        self.app = app
        self.buckets = TokenBuckets(rate, burst, clock) if rate > 0 else None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if self.buckets is not None and scope["type"] == "http" and scope["method"] in WRITE_METHODS:
            client = scope.get("client")
            wait = self.buckets.take(client[0] if client else "?")
            if wait > 0:
                seconds = max(1, math.ceil(wait))
                await _reply(
                    send,
                    429,
                    f"too many write requests from this address (limit {self.buckets.rate:g}/s, "
                    f"burst {self.buckets.burst:g}); retry after {seconds} s",
                    [(b"retry-after", str(seconds).encode())],
                )
                return
        await self.app(scope, receive, send)
