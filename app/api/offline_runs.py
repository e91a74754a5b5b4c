"""Offline runs (``POST /api/run``) in a worker process, so a run never holds the control loop's GIL."""

from __future__ import annotations

import asyncio
import concurrent.futures
import multiprocessing
import os
import threading
import time
from concurrent.futures.process import BrokenProcessPool

from solver import runner, scenario

MAX_RUN_PERIODS = 12_000  # an offline run through the API: at most 2 min of trajectory at 100 Hz
MAX_PENDING_RUNS = 2  # offline runs running or queued; more get 429


def _offline_run(data: dict) -> dict:
    """Runs in a worker process, so an offline run never holds the control loop's GIL."""
    return runner.run(scenario.validate(data))


def _exit_with_parent(parent: int) -> None:
    """A worker's initializer: it ends when the app does, even an app killed with SIGKILL."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(0)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _new_workers() -> concurrent.futures.ProcessPoolExecutor:
    return concurrent.futures.ProcessPoolExecutor(
        max_workers=1,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_exit_with_parent,
        initargs=(os.getpid(),),
    )


class OfflineRuns:
    """One worker process for the API's offline runs, made anew if it dies; on the server's event loop.

    Args:
        max_periods: the longest run taken [periods].
    """

    def __init__(self, max_periods: int = MAX_RUN_PERIODS):
        self.max_periods = max_periods
        self.workers = _new_workers()
        self.pending = 0

    @property
    def busy(self) -> bool:
        """:data:`MAX_PENDING_RUNS` runs are under way: another must wait."""
        return self.pending >= MAX_PENDING_RUNS

    async def run(self, data: dict) -> dict:
        """The result of the validated scenario ``data``, run in the worker (a dead worker is
        replaced and the run tried once more)."""
        self.pending += 1
        try:
            for attempt in (1, 2):
                workers = self.workers
                try:
                    return await asyncio.get_running_loop().run_in_executor(workers, _offline_run, data)
                except BrokenProcessPool:  # the worker died (killed, out of memory): a new one, once
                    if self.workers is workers:
                        self.workers = _new_workers()
                    if attempt == 2:
                        raise
        finally:
            self.pending -= 1

    def shutdown(self) -> None:
        self.workers.shutdown(wait=False, cancel_futures=True)
