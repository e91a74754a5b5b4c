"""The fixed-rate control thread: steps the session at 1/dt in real time and measures itself."""

from __future__ import annotations

import collections
import contextlib
import logging
import os
import threading
import time

import numpy as np

from app.session import Session

logger = logging.getLogger(__name__)

LOOP_NICENESS = -10  # the loop thread's nice value when the OS allows it
MAX_CATCH_UP = 10  # periods (100 ms at 100 Hz) a late loop runs back to back to stay in real time; then it drops them
GIL_SWITCH_INTERVAL = 0.001  # [s] how long the loop may wait for the GIL once it wants it (Python's default: 5 ms)


class ControlLoop:
    """Calls ``session.tick()`` every ``session.dt`` seconds on its own thread.

    Deadlines are absolute (``start + k·dt``), so sleep overshoot does not accumulate. A
    loop held up (by the OS scheduler or the GIL) by up to :data:`MAX_CATCH_UP` periods runs
    the missed periods back to back, so the rate and the simulated time keep up with real
    time; held up longer, it drops the missed deadlines (an *overrun*) instead of bursting.
    """

    def __init__(self, session: Session):
        self.session = session
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._ticks: collections.deque[float] = collections.deque(maxlen=2000)
        self.overruns = 0
        self.periods = 0  # periods run since start, for rates over any window
        self.started = time.monotonic()

    def start(self) -> None:
        self._stop.clear()
        self.started = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="control-loop", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 1.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _run(self) -> None:
        # A control loop runs above the other work of the machine where it may (Linux, root or
        # CAP_SYS_NICE): the browser, trackers and the API's threads then wait, not the arm.
        with contextlib.suppress(OSError, AttributeError):
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), LOOP_NICENESS)
        deadline = time.perf_counter()
        while not self._stop.is_set():
            dt = self.session.dt
            self._ticks.append(time.perf_counter())
            self.periods += 1
            try:
                self.session.tick()
            except Exception:  # the controller never raises; a bug elsewhere must not kill the loop
                logger.exception("control period failed")
                self.session.fault("loop")
            deadline += dt
            now = time.perf_counter()
            if now > deadline + MAX_CATCH_UP * dt:
                self.overruns += 1
                deadline = now
            elif deadline > now:
                time.sleep(deadline - now)

    def stats(self) -> dict[str, float]:
        """Rate over the last second [Hz], and the period jitter p99 over the last 1000 periods [ms]."""
        ticks = np.array(self._ticks)
        now = time.perf_counter()
        rate = float(np.sum(ticks > now - 1.0)) if len(ticks) else 0.0
        periods = np.diff(ticks[-1001:])
        jitter = float(np.percentile(np.abs(periods - self.session.dt), 99) * 1e3) if len(periods) else 0.0
        return {
            "loop_hz": rate,
            "jitter_p99_ms": jitter,
            "overruns": self.overruns,
            "periods": self.periods,
            "uptime_s": time.monotonic() - self.started,
        }
