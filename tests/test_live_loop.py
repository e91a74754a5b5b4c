"""The compiled live loop (app/switching_loop.py, core/live_loop.hpp): which loop runs, the same
periods as the Python loop's, a rate no Python thread can hold back, ``--rate``."""

import subprocess
import sys
import threading
import time

import httpx
import numpy as np
import pytest

from app.session import SERIES, Session
from app.switching_loop import SwitchingLoop
from solver import compiled, scenario
from tests.app_server import ROOT, AppProcess
from tests.conftest import wait_for

pytestmark = [pytest.mark.skipif(not compiled.available(), reason="the compiled core is not built"), pytest.mark.slow]
SCENARIOS = ("s1-vertical", "s2-singularity", "s3-obstacle-elbow", "s4-gaze", "s5-coworker", "s6-view-cone")
PERIODS = 700  # beyond the first leg's end: the way back is followed too
PERSON_SERIES = ("gaze_distance", "view_angle", "separation")
LONG_LEGS = {"s5-coworker": 2000}  # a 16 s leg, longer with its stops for the person


@pytest.mark.parametrize("name", SCENARIOS)
def test_the_compiled_loop_runs_the_periods_of_the_python_loop(name, monkeypatch):
    """Stepped without the clock, the compiled loop gives the Python session's q, statuses and
    plotted metrics (S, S_p and the speed scale among them), period by period, on the way there
    and back (the Python path is the oracle)."""
    with monkeypatch.context() as m:
        m.setenv("COBOT_BACKEND", "python")
        reference = Session(scenario.read(name))
    session = Session(scenario.read(name))
    assert session.compiled_covers()  # s5-coworker's monitoring and walking person among them
    session.attach(compiled.live_loop(session.robot, session.dt, 0.0))
    turns = []  # the periods that began the way back
    for k in range(LONG_LEGS.get(name, PERIODS)):
        leg_time = reference.leg_time
        reference.tick()
        session.live.run_periods(1)
        session.housekeep()
        if reference.leg_time < leg_time:
            turns.append(k)
        assert session.sim_time == pytest.approx(reference.sim_time, abs=1e-12), k
        np.testing.assert_allclose(session.q, reference.q, rtol=0, atol=1e-8, err_msg=f"period {k}")
        assert session.last.status == reference.last.status, k
    assert session.legs_seen >= 1  # the way back was followed
    assert session.trajectory.goal.translation == pytest.approx(reference.trajectory.goal.translation)
    ours, theirs = session.recent(1e9), reference.recent(1e9)
    for series in SERIES[:-1]:  # all but the solve time
        expected = np.array([np.nan if v is None else v for v in theirs[series]], float)
        got = np.array([np.nan if v is None else v for v in ours[series]], float)
        if reference.motion is not None and series in PERSON_SERIES:
            # The period a looping motion restarts with the way back, the compiled loop still sees
            # the person where the motion left them: Python writes the scene, and learns of the
            # turn after the period (one period late; the far person changes no command here).
            got[turns], expected[turns] = np.nan, np.nan
        np.testing.assert_allclose(got, expected, rtol=1e-7, atol=1e-8, err_msg=series)
    state, expected = session.state(), reference.state()
    assert state["metrics"] == pytest.approx(expected["metrics"], abs=1e-8, nan_ok=True)
    assert state["qd"] == pytest.approx(expected["qd"], abs=1e-6)


def test_handed_to_the_compiled_loop_while_monitoring_slows_it_the_scale_carries_over(monkeypatch):
    """s5-coworker on the Python loop until the monitor's scale rises again after the stop, then on
    the compiled loop for 10 periods, then on the Python loop again: the monitor's previous scale
    carries over with the state both ways (its rise is limited by it), so q and the statuses
    stay the Python loop's."""
    with monkeypatch.context() as m:
        m.setenv("COBOT_BACKEND", "python")
        reference = Session(scenario.read("s5-coworker"))
    session = Session(scenario.read("s5-coworker"))
    stopped = False
    for _ in range(3000):
        reference.tick()
        session.tick()
        stopped = stopped or reference.last.status == "protective_stop"
        if stopped and 0.0 < reference.controller.previous_ssm_scale < 0.5:
            break
    else:
        pytest.fail("the monitor never resumed from a stop")
    session.attach(compiled.live_loop(session.robot, session.dt, 0.0))
    for k in range(100):
        reference.tick()
        if k < 10:
            session.live.run_periods(1)
            session.housekeep()
        else:
            if k == 10:
                session.detach()
            session.tick()
        np.testing.assert_allclose(session.q, reference.q, rtol=0, atol=1e-8, err_msg=f"period {k}")
        assert session.last.status == reference.last.status, k
        assert session.metrics["speed_scale"] == pytest.approx(reference.metrics["speed_scale"], abs=1e-9), k


def test_goal_mode_loop_mode_once_and_a_reset_run_as_in_the_python_loop(monkeypatch):
    """The edits between periods reach the compiled loop as they reach the Python one: a goal
    replanned mid-leg, back to the trajectory, the loop mode ``once`` stopping at its end, a reset."""
    with monkeypatch.context() as m:
        m.setenv("COBOT_BACKEND", "python")
        reference = Session(scenario.read("s1-vertical"))
    session = Session(scenario.read("s1-vertical"))
    live = compiled.live_loop(session.robot, session.dt, 0.0)
    session.attach(live)

    def both(periods: int) -> None:
        for k in range(periods):
            reference.tick()
            live.run_periods(1)
            session.housekeep()
            np.testing.assert_allclose(session.q, reference.q, rtol=0, atol=1e-8, err_msg=f"period {k}")
            assert session.running == reference.running and session.mode == reference.mode

    both(150)
    for s in (reference, session):
        s.set_goal([0.6, -0.5, 0.3], [0.0, 1.0, 0.0, 0.0])
    both(200)
    for s in (reference, session):
        s.leave_goal_mode()
        s.set_loop_mode("once")
    both(int(session.trajectory.duration / session.dt) + 20)
    assert not session.running  # stopped at the trajectory's end, as the Python loop does
    for s in (reference, session):
        s.control("reset")
        s.control("play")
    both(50)


class RecordedLiveLoop:
    """The core's live loop, keeping every row it hands over (``(t, q, qd)`` of each period it ran)."""

    def __init__(self, core, periods: list):
        self._core, self._periods = core, periods

    def take_rows(self):
        taken = self._core.take_rows()
        row = compiled.live_row(self._core)
        for values in taken[0]:
            self._periods.append(("compiled", *(values[row.index(name)] for name in ("t", "q", "qd"))))
        return taken

    def __getattr__(self, name):
        return getattr(self._core, name)


def test_a_session_the_core_does_not_cover_runs_in_python_and_comes_back(monkeypatch):
    """A session the core stops covering (as a term without a compiled counterpart would make it):
    the Python loop runs it; covered again, the compiled one. Every period of either loop, the
    hand-overs' among them, follows the last one: qd within a_max·dt of its qd, q moved by dt·qd."""
    declined = threading.Event()
    covers = compiled.CompiledPeriod.covers_live
    monkeypatch.setattr(compiled.CompiledPeriod, "covers_live", lambda *args: not declined.is_set() and covers(*args))
    session = Session(scenario.read("s4-gaze"))
    periods: list[tuple[str, float, np.ndarray, np.ndarray]] = []  # loop, t, q, qd after each period
    live_loop = compiled.live_loop
    monkeypatch.setattr(compiled, "live_loop", lambda *args: RecordedLiveLoop(live_loop(*args), periods))
    tick, robot = session.tick, session.robot

    def python_tick() -> None:
        with session.lock:
            t = session.sim_time
            tick()
            if session.sim_time != t:
                periods.append(("python", session.sim_time, session.q.copy(), session.last.qd.copy()))

    session.tick = python_tick
    loop = SwitchingLoop(session)
    loop.start()
    try:
        assert loop.stats()["loop"] == "compiled"
        assert wait_for(lambda: session.state()["t"] > 0.2)
        declined.set()
        loop.changed.set()
        assert wait_for(lambda: loop.stats()["loop"] == "python")
        t = session.state()["t"]
        assert wait_for(lambda: session.state()["t"] > t + 0.2)  # Python steps it on
        declined.clear()
        loop.changed.set()
        assert wait_for(lambda: loop.stats()["loop"] == "compiled")
        t = session.state()["t"]
        assert wait_for(lambda: session.state()["t"] > t + 0.2)
    finally:
        loop.stop()
    assert session.faults == 0
    loops = [p[0] for p in periods]
    handovers = [k for k in range(1, len(periods)) if loops[k] != loops[k - 1]]
    assert [loops[k] for k in handovers] == ["python", "compiled"], handovers  # there and back, once each
    t = np.array([p[1] for p in periods])
    np.testing.assert_allclose(np.diff(t), session.dt, rtol=0, atol=1e-9)  # every period, once, in order
    q, qd = np.array([p[2] for p in periods]), np.array([p[3] for p in periods])
    step = robot.a_max * session.dt  # the acceleration box of a period (docs/method.md §3)
    for k in range(1, len(periods)):
        where = f"period {k} ({loops[k - 1]} → {loops[k]}, t={t[k]:.2f} s)"
        assert np.all(np.abs(qd[k] - qd[k - 1]) <= step + 1e-9), (where, qd[k] - qd[k - 1])
        np.testing.assert_allclose(q[k] - q[k - 1], session.dt * qd[k], rtol=0, atol=1e-9, err_msg=where)
    assert np.all(np.abs(q[0] - session.scenario.q0) <= np.abs(qd[0]) * session.dt + 1e-9)  # from q0


class TimedLiveLoop:
    """The core's live loop, keeping the period starts each ``timings(n)`` with ``n > 0`` returned."""

    def __init__(self, core, starts: list):
        self._core, self._starts = core, starts

    def timings(self, n: int):
        taken = self._core.timings(n)
        if n > 0:
            self._starts.append(np.array(taken[0]))
        return taken

    def __getattr__(self, name):
        return getattr(self._core, name)


def test_the_jitter_the_loop_reports_is_that_of_its_period_starts(monkeypatch):
    """``stats()``'s jitter figures, computed again here from the core's own period starts (the
    ones that call read): the median, 99th percentile and largest ``|period − dt|``, and the rate."""
    read: list[np.ndarray] = []
    live_loop = compiled.live_loop
    monkeypatch.setattr(compiled, "live_loop", lambda *args: TimedLiveLoop(live_loop(*args), read))
    session = Session(scenario.read("s4-gaze"))
    loop = SwitchingLoop(session)
    loop.start()
    try:
        assert wait_for(lambda: loop.stats()["periods"] > 150)  # beyond a second of periods
        read.clear()
        stats = loop.stats(window=60)  # the loop has run less than that: every start is in the window
    finally:
        loop.stop()
    assert stats["loop"] == "compiled"
    (starts,) = read
    assert len(starts) > 150 and np.all(np.diff(starts) > 0)
    jitter = np.sort(np.abs(np.diff(starts) - session.dt)) * 1e3  # [ms]
    p50 = 0.5 * (jitter[(len(jitter) - 1) // 2] + jitter[len(jitter) // 2])
    assert stats["jitter_p50_ms"] == pytest.approx(p50, rel=1e-9, abs=1e-12)
    assert stats["jitter_max_ms"] == pytest.approx(jitter[-1], rel=1e-9, abs=1e-12)
    rank = 0.99 * (len(jitter) - 1)  # the 99th percentile, between its two neighbours
    assert jitter[int(np.floor(rank))] <= stats["jitter_p99_ms"] <= jitter[int(np.ceil(rank))]
    assert 0 < stats["jitter_p50_ms"] <= stats["jitter_p99_ms"] <= stats["jitter_max_ms"]
    assert stats["loop_hz"] == pytest.approx(1.0 / session.dt, abs=0.1 / session.dt)  # starts of the last second
    assert stats["loop_hz"] <= np.sum(starts > starts[-1] - 1.0)


def test_a_thread_that_holds_the_gil_does_not_delay_the_compiled_loop():
    """A C call that holds the GIL for a while (the builtin sum over a range does not let go):
    the Python thread stands still meanwhile, the compiled loop runs every period."""
    session = Session(scenario.read("s4-gaze"), rate=1000.0)
    loop = SwitchingLoop(session)
    loop.start()
    ticks: list[float] = []
    stop = threading.Event()

    def python_ticker() -> None:
        while not stop.is_set():
            ticks.append(time.monotonic())
            time.sleep(0.001)

    ticker = threading.Thread(target=python_ticker)
    ticker.start()
    try:
        assert wait_for(lambda: loop.stats()["periods"] > 100)
        first = loop.stats(window=60)
        started = time.monotonic()
        sum(range(40_000_000))  # holds the GIL: no Python thread runs until it returns
        held = time.monotonic() - started
        last = loop.stats(window=60)
    finally:
        stop.set()
        ticker.join()
        loop.stop()
    gaps = np.diff([t for t in ticks if started - 0.01 <= t <= started + held + 0.01])
    assert held > 0.3 and gaps.max() > 0.8 * held  # the GIL was held: the Python thread stood still
    periods = last["periods"] - first["periods"]
    # the Python loop counts 1 period here; the compiled one all but what the VM's own stalls drop
    assert last["loop"] == "compiled" and periods >= 0.8 * held * 1000, (periods, held)
    assert last["uptime_s"] - first["uptime_s"] >= held


@pytest.fixture(scope="module")
def app_1khz():
    process = AppProcess("--headless", "--rate", "1000")
    process.wait_ready()
    yield process
    process.stop()


def test_the_app_runs_its_loop_at_1_khz(app_1khz):
    with httpx.Client(base_url=app_1khz.url, timeout=10) as client:
        first, t0 = client.get("/api/health").json(), client.get("/api/state").json()["t"]
        time.sleep(2.0)
        last, t1 = client.get("/api/health").json(), client.get("/api/state").json()["t"]
    assert last["loop"] == "compiled" and last["rate_hz"] == 1000
    rate = (last["periods"] - first["periods"]) / (last["uptime_s"] - first["uptime_s"])  # the loop's own count
    assert rate >= 900, rate  # 1 kHz less what this VM's stalls drop (docs/core.md's live-loop table)
    assert t1 - t0 == pytest.approx((last["periods"] - first["periods"]) * 1e-3, abs=0.1)  # 1 ms a period
    for key in ("missed_periods", "overruns", "uptime_s"):
        assert key in last
    # a real clock's periods are never all exactly 1 ms: their jitter is measured, in order
    assert 0 < last["jitter_p50_ms"] <= last["jitter_p99_ms"] <= last["jitter_max_ms"]


@pytest.mark.parametrize("rate", ["5", "1001", "0", "nan"])
def test_a_rate_out_of_range_exits_2_naming_the_flag(rate):
    done = subprocess.run(
        [sys.executable, "-m", "app", "--headless", "--rate", rate],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and "--rate" in done.stderr, done.stderr


@pytest.mark.parametrize("name", ("s1-vertical", "s3-obstacle-elbow", "s5-coworker"))
def test_on_the_simulated_arm_the_compiled_loop_runs_the_periods_of_the_python_loop(name, monkeypatch):
    """The MuJoCo plant stepped in the core's loop (core/plant/) as the Python loop steps
    solver/plant.py: the simulated joints, the commanded ones and the statuses period by period,
    a walking coworker's body moving in the simulation too (the Python path is the oracle)."""
    with monkeypatch.context() as m:
        m.setenv("COBOT_BACKEND", "python")
        reference = Session(scenario.read(name), plant="mujoco")
    session = Session(scenario.read(name), plant="mujoco")
    assert session.compiled_covers()
    session.attach(compiled.live_loop(session.robot, session.dt, 0.0))
    for k in range(300):
        reference.tick()
        session.live.run_periods(1)
        session.housekeep()
        np.testing.assert_allclose(session.q, reference.q, rtol=0, atol=1e-8, err_msg=f"period {k}")
        np.testing.assert_allclose(session.q_command, reference.q_command, rtol=0, atol=1e-8, err_msg=f"period {k}")
        assert session.last.status == reference.last.status, k
    assert np.abs(session.q_command - session.q).max() > 1e-6  # a real plant: the arm lags its command
    contact = lambda state: {k: v for k, v in state.items() if k != "q_command"}  # noqa: E731
    assert contact(session.plant_state()) == contact(reference.plant_state())


def test_in_the_compiled_loop_an_obstacle_moved_or_added_live_is_touched_in_the_simulation():
    """The core's plant places the scene's obstacles each period (a box moved over the hand
    presses on it without a rebuild), and a box added rebuilds the simulation, handed to the core
    with the scene; avoidance off, the contacts are measured and named."""
    session = Session(scenario.read("s1-vertical"), plant="mujoco")
    session.patch_params({"collision": {"enabled": False}})
    far = {"id": "lid", "shape": "box", "center": [2.0, 2.0, 2.0], "size": [0.3, 0.3, 0.05]}
    session.add_obstacle(far)
    session.attach(compiled.live_loop(session.robot, session.dt, 0.0))

    def periods(count: int) -> list:
        seen = []
        for _ in range(count):
            session.live.run_periods(1)
            session.housekeep()
            seen.append((session.contact.force, session.contact.touched))
        return seen

    assert all(force == 0.0 for force, _ in periods(5))
    built = session.plant
    hand = np.array(session.state()["ee"]["position"])
    session.update_obstacle("lid", {**far, "center": (hand + [0.0, 0.0, 0.1]).tolist()})
    pressed = periods(100)
    assert session.plant is built  # moved, not rebuilt
    assert max(force for force, _ in pressed) > 1.0 and {w for _, w in pressed} <= {"lid", None}
    session.add_obstacle({"id": "crate", "shape": "box", "center": [2.0, -2.0, 2.0], "size": [0.1, 0.1, 0.1]})
    periods(3)
    assert session.plant is not built  # rebuilt at the arm's joints, the lid still on the hand
    assert max(force for force, _ in periods(100)) > 1.0
