"""The load the app is measured under (tests/test_load.py, tools/live_bench.py): websocket stream
clients and API writers and readers at fixed rates against a running app, as a GUI, a tracker
and dashboards would load it."""

from __future__ import annotations

import asyncio
import collections
import contextlib
import os
import threading
import time

import httpx
import websockets

STREAM_CLIENTS = 20
WRITERS = {  # name → rate [Hz]; 170 writes/s in all, under the default 200/s per client address
    "tracker": 100.0,  # PUT /api/human with a timeout, as an external human tracker
    "obstacle": 50.0,  # PUT /api/obstacles/{id}, as a dragged obstacle
    "params": 20.0,  # PATCH /api/params, as a slider
}
READERS = {"state": 20.0, "history": 2.0}
LOAD_OBSTACLE = {"id": "load", "shape": "sphere", "center": [1.0, 0, 0], "radius": 0.05}


def paced(rate: float, stop: threading.Event):
    """Yields at ``rate`` [Hz] on absolute deadlines until ``stop``."""
    period, deadline, k = 1.0 / rate, time.perf_counter(), 0
    while not stop.is_set():
        yield k
        k += 1
        deadline += period
        pause = deadline - time.perf_counter()
        if pause > 0:
            time.sleep(pause)
        else:
            deadline = time.perf_counter()


class Load:
    """Stream clients, writers and readers on their own threads until :meth:`stop`.

    Args:
        url: the app's API (``http://127.0.0.1:PORT``).
        tracker_sway: how far the tracker moves the person's eyes [m] (0: a person standing still).
        niceness: the nice value of the load's threads (on the app's machine the load should wait
            for the app, not the other way round).
    """

    def __init__(self, url: str, tracker_sway: float = 0.05, niceness: int = 0):
        self.url, self.tracker_sway, self.niceness = url, tracker_sway, niceness
        self.statuses: collections.Counter = collections.Counter()  # (name, HTTP status) → count
        self.errors: list[str] = []
        self.received = [0] * STREAM_CLIENTS  # stream messages per client
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    def prepare(self) -> None:
        """The obstacle the obstacle writer drags."""
        with httpx.Client(base_url=self.url, timeout=10) as c:
            c.post("/api/obstacles", json=LOAD_OBSTACLE).raise_for_status()

    def start(self) -> None:
        self._threads = [threading.Thread(target=self._niced, args=(lambda: asyncio.run(self._streams()),))]
        self._threads += [
            threading.Thread(target=self._niced, args=(lambda item=item: self._worker(*item),))
            for item in {**WRITERS, **READERS}.items()
        ]
        for thread in self._threads:
            thread.start()

    def stop(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=15)

    def _niced(self, run) -> None:
        if self.niceness:
            with contextlib.suppress(OSError):
                os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), self.niceness)
        run()

    def _request(self, client: httpx.Client, name: str, k: int) -> httpx.Response:
        if name == "tracker":
            eye = [1.2, -0.9 + self.tracker_sway * ((k % 40) / 40), 0.6]
            return client.put("/api/human", json={"eye": eye, "gaze": [-1.0, 0.6, -0.6], "timeout": 0.5})
        if name == "obstacle":
            return client.put(
                "/api/obstacles/load", json={"shape": "sphere", "center": [1.0, 0.001 * (k % 100), 0], "radius": 0.05}
            )
        if name == "params":
            return client.patch("/api/params", json={"manipulability": {"alpha": float(1000 + k % 10)}})
        if name == "state":
            return client.get("/api/state")
        return client.get("/api/history", params={"seconds": 5})

    def _worker(self, name: str, rate: float) -> None:
        with httpx.Client(base_url=self.url, timeout=10) as client:
            for k in paced(rate, self._stop):
                try:
                    self.statuses[(name, self._request(client, name, k).status_code)] += 1
                except httpx.HTTPError as error:
                    self.errors.append(f"{name}: {error!r}")

    async def _streams(self) -> None:
        port = self.url.rsplit(":", 1)[1]

        async def one(i: int) -> None:
            async with websockets.connect(f"ws://127.0.0.1:{port}/api/stream", max_size=2**20) as ws:
                while not self._stop.is_set():
                    await asyncio.wait_for(ws.recv(), timeout=5)
                    self.received[i] += 1

        results = await asyncio.gather(*(one(i) for i in range(STREAM_CLIENTS)), return_exceptions=True)
        self.errors.extend(f"stream: {r!r}" for r in results if isinstance(r, Exception))
