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
JITTER_WINDOW = 10.0  # [s] the periods the jitter statistics cover by default
TICKS_KEPT = 1 << 16  # period starts kept (65 s at 1 kHz)


def jitter_stats(starts: np.ndarray, dt: float, now: float) -> dict[str, float]:
    """Rate over the last second [Hz], and the jitter ``|period − dt|`` of the periods between
    ``starts`` [s]: median, p99 and max [ms]."""
    jitter = np.abs(np.diff(starts) - dt) * 1e3
    percentiles = np.percentile(jitter, [50, 99]) if len(jitter) else (0.0, 0.0)
    return {
        "loop_hz": float(np.sum(starts > now - 1.0)),
        "jitter_p50_ms": float(percentiles[0]),
        "jitter_p99_ms": float(percentiles[1]),
        "jitter_max_ms": float(jitter.max()) if len(jitter) else 0.0,
    }


class ControlLoop:
    """Calls ``session.tick()`` every ``session.dt`` seconds on its own thread.

    Deadlines are absolute (``start + k·dt``), so sleep overshoot does not accumulate. A
    loop held up (by the OS scheduler or the GIL) by up to :data:`MAX_CATCH_UP` periods runs
    the missed periods back to back, so the rate and the simulated time keep up with real
    time; held up longer, it drops the missed deadlines (an *overrun*) instead of bursting.
    A period that begins after the next one's deadline is *missed*.

    It runs the sessions the compiled loop does not cover (app/switching_loop.py).
    """

    def __init__(self, session: Session):
        self.session = session
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._ticks: collections.deque[float] = collections.deque(maxlen=TICKS_KEPT)
        self.overruns = 0
        self.missed = 0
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
            start = time.perf_counter()
            self._ticks.append(start)
            self.periods += 1
            self.missed += start - deadline >= dt
            try:
                self.session.tick()
            except Exception:  # the controller never raises; a bug elsewhere must not kill the loop
                logger.exception("control period failed")
                self.session.fault("loop")
            deadline += dt
            now = time.perf_counter()
            if now > deadline + MAX_CATCH_UP * dt:
                self.overruns += 1
                self.missed += int((now - deadline) / dt)
                deadline = now
            elif deadline > now:
                time.sleep(deadline - now)

    def stats(self, window: float = JITTER_WINDOW) -> dict[str, float]:
        """Rate over the last second [Hz], the period jitter over the last ``window`` seconds
        (:func:`jitter_stats`), missed periods and overruns since start."""
        ticks = np.array(self._ticks)
        now = time.perf_counter()
        return {
            "loop": "python",
            "rate_hz": 1.0 / self.session.dt,
            **jitter_stats(ticks[ticks > now - window], self.session.dt, now),
            "missed_periods": self.missed,
            "overruns": self.overruns,
            "periods": self.periods,
            "uptime_s": time.monotonic() - self.started,
        }
