"""The state feed behind ``WS /api/stream``: one encoding per tick, shared by every client.

However many clients are connected, the session's state is read (under its lock) and
encoded once per tick, on the server's event loop; each client sends the latest text. A
client that reads slowly only delays its own coroutine and skips to the newest state, so
neither memory nor the control loop's share of the GIL grows with the number of clients.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable

from app.api.strict_json import to_json

STREAM_HZ = 30.0
MAX_STREAMS = 64  # websocket clients at once; more are closed with 1013 (try again later)


class StateFeed:
    """Publishes ``read()`` as JSON text at ``hz`` while at least one client listens.

    Args:
        read: returns the state to publish (``Session.state``).
        hz: publishing rate [Hz].
        max_clients: clients served at once; :meth:`join` refuses more.
    """

    def __init__(self, read: Callable[[], dict], hz: float = STREAM_HZ, max_clients: int = MAX_STREAMS):
        self.read, self.period, self.max_clients = read, 1.0 / hz, max_clients
        self.clients = 0
        self.text = ""
        self.sequence = 0
        self._fresh: asyncio.Event | None = None
        self._task: asyncio.Task | None = None

    def join(self) -> bool:
        """Registers a client; False when ``max_clients`` are connected already."""
        if self.clients >= self.max_clients:
            return False
        self.clients += 1
        if self._task is None or self._task.done():
            self._fresh = asyncio.Event()
            self._task = asyncio.get_running_loop().create_task(self._publish())
        return True

    def leave(self) -> None:
        self.clients = max(0, self.clients - 1)

    async def next(self, after: int) -> tuple[int, str]:
        """The newest text once its sequence number is above ``after``."""
        while self.sequence <= after:
            await self._fresh.wait()
        return self.sequence, self.text

    async def _publish(self) -> None:
        loop = asyncio.get_running_loop()
        deadline = loop.time()
        while self.clients > 0:
            try:
                self.text = to_json(self.read())
            except Exception:  # a bad state must not end the feed for everyone; the last text stands
                self.text = self.text or "{}"
            self.sequence += 1
            fresh, self._fresh = self._fresh, asyncio.Event()
            fresh.set()
            deadline = max(deadline + self.period, loop.time())
            await asyncio.sleep(deadline - loop.time())
        fresh, self._fresh = self._fresh, asyncio.Event()
        fresh.set()  # wakes any waiter so it can notice it is alone

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
