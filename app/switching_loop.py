"""The switching loop: the compiled loop thread where it covers the session, else the Python one.

The compiled loop (core/live_loop.hpp, docs/method.md §13) runs the session's periods on a C++
thread that holds no GIL while it waits and steps, so that the servers' Python threads cannot
delay it. A housekeeping thread here does what is not per period at :data:`HOUSEKEEPING_HZ` (and
at once after an edit): it reads the periods the loop ran into the session's state and history,
writes the scene as time changes it, and picks the loop that runs the session: the compiled one
while the controller's compiled period covers the session's terms and scene
(solver/compiled.py ``covers_live``), else :class:`app.loop.ControlLoop`, which steps the session in Python as before.
"""

from __future__ import annotations

import logging
import threading
import time

from app.loop import JITTER_WINDOW, TICKS_KEPT, ControlLoop, jitter_stats
from app.session import Session
from solver import compiled

logger = logging.getLogger(__name__)

HOUSEKEEPING_HZ = 50.0
# The share of each period the compiled thread spins before its deadline rather than sleep to it:
# this kernel (PREEMPT_NONE, a VM) wakes a sleeping thread late by up to milliseconds under load,
# a spinning one is already running (docs/method.md §13; measured in docs/core.md's live loop rows).
SPIN_SHARE = 0.2


class SwitchingLoop:
    """Runs ``session`` at ``1 / session.dt``: the compiled loop (solver._core.LiveLoop) when it
    covers the session, else :class:`app.loop.ControlLoop`.

    Args:
        session: the live session.
        compiled_allowed: False keeps the Python loop whatever the session (``COBOT_BACKEND=python``
            makes the session's controller uncovered anyway).
        spin: the compiled thread's spin before each deadline [s] (0: it only sleeps); None:
            :data:`SPIN_SHARE` of the period.
    """

    def __init__(self, session: Session, compiled_allowed: bool = True, spin: float | None = None):
        self.session = session
        self.python = ControlLoop(session)
        self.compiled_allowed = compiled_allowed and compiled.available()
        self.spin = spin
        self.core = None  # solver._core.LiveLoop of the session's robot and period, while there is one
        self._core_robot = None
        self.changed = threading.Event()  # set by an edit: housekeep now
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.started = time.monotonic()
        self._core_faults = 0  # the compiled loop's faults counted so far
        self._retired = [0, 0, 0]  # periods, missed periods and overruns of compiled loops replaced

    @property
    def running(self) -> str:
        """Which loop runs the session: ``compiled`` or ``python``."""
        return "compiled" if self.core is not None and self.core.alive else "python"

    @property
    def alive(self) -> bool:
        compiled_alive = self.core is not None and self.core.alive
        return self._thread is not None and self._thread.is_alive() and (self.python.alive or compiled_alive)

    def start(self) -> None:
        self._stop.clear()
        self.started = time.monotonic()
        self.session.on_change = self.changed.set
        self._choose(self.session.compiled_covers())
        self._thread = threading.Thread(target=self._run, name="live-housekeeping", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 1.0) -> None:
        self._stop.set()
        self.changed.set()
        if self._thread is not None:
            self._thread.join(timeout)
        self.python.stop(timeout)
        if self.core is not None:
            self.session.detach()
            self.core.stop()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.changed.wait(1.0 / HOUSEKEEPING_HZ)
            self.changed.clear()
            if self._stop.is_set():
                return
            try:
                self._choose(self.session.housekeep())
                self._count_faults()
            except Exception:  # a bug here must not stop the periods, which run elsewhere
                logger.exception("live housekeeping failed")
                self.session.fault("housekeeping")

    def _choose(self, covered: bool) -> None:
        """Hands the session to the compiled loop when it ``covered`` the session (and may run),
        else to the Python one."""
        if self.compiled_allowed and covered:
            if self.python.alive:
                self.python.stop()
            with self.session.lock:
                self._compiled_core()
                if self.session.live is not self.core:
                    self.session.attach(self.core)
            if not self.core.alive:
                self.core.start()
        else:
            if self.core is not None and self.core.alive:
                self.session.detach()
                self.core.stop()
            if not self.python.alive:
                self.python.start()

    def _count_faults(self) -> None:
        """A compiled period that raised (a defect: the core raises for wrong sizes only, which the
        bindings check) counts as a fault of the session, as a Python period that raised does."""
        faults = self.core.timings(0)[4] if self.core is not None else 0
        for _ in range(faults - self._core_faults):
            self.session.fault("loop")
        self._core_faults = faults

    def _compiled_core(self) -> None:
        """A compiled loop for the session's robot and period (a new one when they changed)."""
        session = self.session
        if self.core is not None and self._core_robot is session.robot and self.core.dt == session.dt:
            return
        if self.core is not None:
            self.core.stop()
            self._retired = [a + b for a, b in zip(self._retired, self.core.timings(0)[1:4])]
        spin = SPIN_SHARE * session.dt if self.spin is None else self.spin
        self.core = compiled.live_loop(session.robot, session.dt, spin)
        self._core_faults = 0
        self._core_robot = session.robot

    def stats(self, window: float = JITTER_WINDOW) -> dict[str, float]:
        """The running loop's rate over the last second [Hz] and period jitter over the last
        ``window`` seconds (:func:`app.loop.jitter_stats`); missed periods, overruns and periods
        since start of both loops."""
        python = self.python.stats(window)
        if self.running == "python":
            stats = python
        else:
            starts, *_ = self.core.timings(min(TICKS_KEPT, int(window / self.session.dt) + 1))
            now = time.monotonic()  # the steady clock's, as the core's starts
            stats = jitter_stats(starts[starts > now - window], self.session.dt, now)
        counts = self.core.timings(0)[1:4] if self.core is not None else (0, 0, 0)
        periods, missed, overruns = (a + b for a, b in zip(self._retired, counts))
        return {
            "loop": self.running,
            "rate_hz": 1.0 / self.session.dt,
            "scheduling": self.core.scheduling if self.running == "compiled" else "python",
            **{k: stats[k] for k in ("loop_hz", "jitter_p50_ms", "jitter_p99_ms", "jitter_max_ms")},
            "missed_periods": python["missed_periods"] + missed,
            "overruns": python["overruns"] + overruns,
            "periods": python["periods"] + periods,
            "uptime_s": time.monotonic() - self.started,
        }
