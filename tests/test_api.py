"""The HTTP and WebSocket API through a real server on a free port (docs/api.md)."""

import asyncio
import json
import math
import threading
import time

import httpx
import numpy as np
import pytest
from websockets.sync.client import connect

from app.api import create_api
from app.loop import ControlLoop
from app.session import Session
from solver import scenario
from solver.controller import FALLBACK_STATUSES
from solver.qp import QpSolver
from tests.app_server import AppProcess
from tests.conftest import loop_rates, wait_for

OBSTACLE = {"shape": "sphere", "center": [0.6, -0.5, 0.3], "radius": 0.05}


def test_health_and_state(client):
    first = client.get("/api/health").json()
    assert wait_for(lambda: client.get("/api/health").json()["periods"] > first["periods"])
    health = client.get("/api/health").json()
    assert health["status"] == "ok" and health["uptime_s"] > first["uptime_s"] > 0
    assert health["periods"] > first["periods"] and health["loop_hz"] > 0  # it runs; its rate under load: test_load.py
    state = client.get("/api/state").json()
    for key in ("t", "q", "qd", "ee", "reference", "metrics", "solve_time_us", "status", "running"):
        assert key in state
    assert len(state["q"]) == 7 and state["running"] is True
    assert wait_for(lambda: client.get("/api/state").json()["t"] > state["t"])  # simulated time advances


def test_health_counts_the_fallback_periods(monkeypatch):
    """``fallback_periods``: each period a forced solver failure lasts counts once; normal play counts none."""
    monkeypatch.setenv("COBOT_BACKEND", "python")  # the failure is forced into the Python path's solver
    session = Session(scenario.read("s1-vertical"))
    loop = ControlLoop(session)  # not started: the test steps the session and gives the loop its ticks
    transport = httpx.ASGITransport(create_api(session, loop))

    def health() -> dict:
        async def get() -> dict:
            async with httpx.AsyncClient(transport=transport, base_url="http://127.0.0.1") as c:
                return (await c.get("/api/health")).json()

        return asyncio.run(get())

    for _ in range(150):  # normal play
        session.tick()
    # 200 period starts on the loop's clock, the last 0.5 s ago, each k-th late by k % 7 · 0.1 ms
    dt, late = session.dt, (np.arange(200) % 7) * 1e-4
    starts = time.perf_counter() - 0.5 - dt * np.arange(200)[::-1] + late
    loop._ticks.extend(starts)
    normal = health()
    assert normal["fallback_periods"] == 0
    assert {"loop_hz", "overruns", "periods", "uptime_s"} <= normal.keys()
    jitter = np.abs(np.diff(late)) * 1e3  # |period − dt| [ms]: 0.1 ms six times in seven, 0.6 ms once
    assert normal["jitter_p50_ms"] == pytest.approx(np.median(jitter), abs=1e-6) == 0.1  # [ms], to 1 ns
    assert normal["jitter_p99_ms"] == pytest.approx(np.percentile(jitter, 99), abs=1e-6)
    assert normal["jitter_max_ms"] == pytest.approx(0.6, abs=1e-6)
    assert 0 < normal["jitter_p50_ms"] < normal["jitter_p99_ms"] <= normal["jitter_max_ms"]
    monkeypatch.setattr(QpSolver, "solve", lambda self, problem: None)  # every rung of the ladder fails
    for _ in range(7):
        session.tick()
        assert session.last.status in FALLBACK_STATUSES
    assert health()["fallback_periods"] == 7
    monkeypatch.undo()
    for _ in range(100):  # the solver is back; the arm may take a few fallback periods to catch up
        session.tick()
    settled = health()["fallback_periods"]
    for _ in range(150):  # normal play again: the count stays
        session.tick()
        assert session.last.status == "ok"
    assert health()["fallback_periods"] == settled >= 7


def test_params_patch_changes_only_the_keys_given(client):
    before = client.get("/api/params").json()
    after = client.patch("/api/params", json={"manipulability": {"alpha": 1234.0}, "q_weight": 2.0}).json()
    assert after["manipulability"]["alpha"] == 1234.0 and after["q_weight"] == 2.0
    assert after["collision"] == before["collision"]
    assert after["manipulability"]["order"] == before["manipulability"]["order"]
    assert client.get("/api/params").json() == after
    client.patch("/api/params", json={"manipulability": before["manipulability"], "q_weight": before["q_weight"]})


BAD_PARAMS = [
    ({"manipulability": {"alpha": -1}}, "alpha"),
    ({"human": {"beta": -5}}, "beta"),
    ({"collision": {"d_s": 0.3}}, "d_s"),
    ({"collision": {"radius": 1}}, "radius"),
    ({"nonsense": 1}, "nonsense"),
    ({"relaxation": {"enabled": "yes"}}, "enabled"),
    ({"joint_limits": {"rho_s": 0.5, "rho_i": 0.1}}, "rho_s"),
]


@pytest.mark.parametrize("body,field", BAD_PARAMS, ids=[f for _, f in BAD_PARAMS])
def test_bad_params_are_rejected_and_change_nothing(client, body, field):
    before = client.get("/api/params").json()
    response = client.patch("/api/params", json=body)
    assert response.status_code == 422
    assert field in json.dumps(response.json()["detail"])
    assert client.get("/api/params").json() == before


def test_nan_and_infinity_are_rejected(client):
    before = client.get("/api/params").json()
    for text in ('{"collision": {"xi": NaN}}', '{"manipulability": {"alpha": Infinity}}'):
        response = client.patch("/api/params", content=text, headers={"content-type": "application/json"})
        assert response.status_code == 422
    assert client.get("/api/params").json() == before


def test_obstacles_round_trip(client):
    created = client.post("/api/obstacles", json=OBSTACLE)
    assert created.status_code == 201
    obstacle_id = created.json()["id"]
    listed = {o["id"]: o for o in client.get("/api/obstacles").json()}
    assert listed[obstacle_id]["radius"] == 0.05
    moved = client.put(f"/api/obstacles/{obstacle_id}", json={**OBSTACLE, "center": [0.7, -0.5, 0.3]})
    assert moved.status_code == 200 and moved.json()["center"] == [0.7, -0.5, 0.3]
    named = client.post(
        "/api/obstacles", json={**OBSTACLE, "id": "table", "shape": "box", "size": [0.3, 0.3, 0.1], "radius": None}
    )
    assert named.status_code == 422  # a box has no radius
    box = {"id": "table", "shape": "box", "center": [0.6, -0.6, -0.2], "size": [0.3, 0.3, 0.1]}
    assert client.post("/api/obstacles", json=box).json() == {"id": "table"}
    assert client.post("/api/obstacles", json=box).status_code == 422  # duplicate id
    assert client.delete(f"/api/obstacles/{obstacle_id}").status_code == 204
    assert client.delete("/api/obstacles/table").status_code == 204
    assert client.get("/api/obstacles").json() == []


@pytest.mark.parametrize(
    "body",
    [
        {**OBSTACLE, "radius": -0.1},
        {**OBSTACLE, "radius": 0},
        {**OBSTACLE, "center": [0, 0]},
        {**OBSTACLE, "colour": "red"},
        {"shape": "cone", "center": [0, 0, 0]},
    ],
)
def test_bad_obstacles_are_rejected(client, body):
    before = client.get("/api/obstacles").json()
    assert client.post("/api/obstacles", json=body).status_code == 422
    assert client.get("/api/obstacles").json() == before


def test_unknown_ids_are_404(client):
    assert client.put("/api/obstacles/nope", json=OBSTACLE).status_code == 404
    assert client.delete("/api/obstacles/nope").status_code == 404
    assert client.post("/api/scenario", json={"name": "nope"}).status_code == 404


@pytest.mark.parametrize("path", ["/api/scenario", "/api/run"])
@pytest.mark.parametrize("name", ["", "a b", 5, None])
def test_a_shipped_name_that_cannot_be_one_is_422_naming_it(client, path, name):
    before = client.get("/api/state").json()["scenario"]
    response = client.post(path, json={"name": name})
    assert response.status_code == 422, response.text
    assert response.json()["detail"][0]["loc"] == ["body", "name"]
    assert client.get("/api/state").json()["scenario"] == before


def test_human_round_trip_and_zero_gaze(client):
    put = client.put("/api/human", json={"eye": [1.0, -0.5, 0.5], "gaze": [-1.0, 0.0, 0.0]})
    assert put.status_code == 200
    assert client.get("/api/human").json() == {"eye": [1.0, -0.5, 0.5], "gaze": [-1.0, 0.0, 0.0]}
    assert client.put("/api/human", json={"eye": [1.0, -0.5, 0.5], "gaze": [0, 0, 0]}).status_code == 422
    assert client.put("/api/human", json={"eye": [1.0, math.pi], "gaze": [1, 0, 0]}).status_code == 422
    assert client.get("/api/human").json()["gaze"] == [-1.0, 0.0, 0.0]


def test_control_pause_step_play_reset(client):
    paused = client.post("/api/control", json={"action": "pause"}).json()
    assert paused["running"] is False
    t0 = client.get("/api/state").json()["t"]
    time.sleep(0.2)
    assert client.get("/api/state").json()["t"] == t0
    stepped = client.post("/api/control", json={"action": "step"}).json()
    assert stepped["t"] == pytest.approx(t0 + 0.01)
    assert client.post("/api/control", json={"action": "reset"}).json()["t"] == 0.0
    assert client.post("/api/control", json={"action": "jump"}).status_code == 422
    assert client.post("/api/control", json={"action": "play"}).json()["running"] is True


def test_scenario_loading(client):
    loaded = client.post("/api/scenario", json={"name": "s3-obstacle-elbow"}).json()
    assert loaded["scenario"] == "s3-obstacle-elbow"
    assert [o["id"] for o in client.get("/api/obstacles").json()] == ["ball"]
    bad = client.post(
        "/api/scenario",
        json={"name": "x", "q0": [0] * 7, "trajectory": {"duration": -1, "goal": {"offset": [0, 0, 0]}}},
    )
    assert bad.status_code == 422 and "trajectory.duration" in bad.text
    assert client.get("/api/state").json()["scenario"] == "s3-obstacle-elbow"
    client.post("/api/scenario", json={"name": "s1-vertical"})


def test_offline_run_leaves_the_live_session_alone(client):
    before = client.get("/api/params").json()
    result = client.post("/api/run", json={"name": "s1-vertical"}).json()
    assert len(result["t"]) == 301 and result["summary"]["max_position_error"] < 1e-3
    assert client.get("/api/params").json() == before
    too_long = {
        "name": "long",
        "q0": [0.3, -0.4, -0.8, 1.2, 0.5, 1.0, 0.0],
        "trajectory": {"duration": 1000, "goal": {"offset": [0, 0, 0.1]}},
    }
    assert client.post("/api/run", json=too_long).status_code == 422


def test_history(client):
    history = client.get("/api/history", params={"seconds": 1}).json()
    assert set(history) >= {"t", "manipulability_normalized", "deviation", "solve_time_us"}
    assert 0 < history["t"][-1] - history["t"][0] <= 1.0 + 1e-9
    assert client.get("/api/history", params={"seconds": -1}).status_code == 422


def test_websocket_streams_state_at_about_30_hz(app):
    """Counted on the loop's own clock (the simulated t of each state), not the test's: one state about
    every third 10 ms period, not one per period."""
    with connect(f"ws://127.0.0.1:{app.api_port}/api/stream") as websocket:
        messages = [json.loads(websocket.recv(timeout=5)) for _ in range(31)]
    t = np.array([m["t"] for m in messages])
    assert np.all(np.diff(t) >= 0) and t[-1] > t[0]
    assert 0.02 <= np.median(np.diff(t)) <= 0.05  # 30 Hz: 3 or 4 periods apart


@pytest.mark.slow
def test_loop_holds_its_rate_while_the_api_is_hammered(app):
    stop = threading.Event()
    counts, failures = [], []

    def hammer(path, method="GET", body=None):
        # Collected, asserted in the test's thread: an assert failing here would only be a warning.
        n = 0
        try:
            with httpx.Client(base_url=app.url, timeout=10) as c:
                while not stop.is_set():
                    status = c.request(method, path, json=body).status_code
                    if status >= 500:
                        failures.append(f"{method} {path}: {status}")
                    n += 1
        except Exception as error:
            failures.append(f"{method} {path}: {error!r}")
        finally:
            counts.append(n)

    workers = [
        threading.Thread(target=hammer, args=("/api/state",)),
        threading.Thread(target=hammer, args=("/api/params", "PATCH", {"manipulability": {"alpha": 10.0}})),
    ]
    twin = AppProcess("--headless", "--scenario", "s1-vertical")  # not hammered, measured in the same window
    try:
        twin.wait_ready()
        for w in workers:
            w.start()
        hammered, reference = loop_rates([app.url, twin.url], 3.0)
    finally:
        stop.set()
        for w in workers:
            if w.is_alive():
                w.join()
        twin.stop()
    assert not failures, failures[:5]
    assert len(counts) == len(workers) and sum(counts) > 100
    assert hammered >= 0.9 * reference, (hammered, reference)  # relative: the machine's other load slows both


@pytest.mark.slow
def test_sigint_stops_within_two_seconds():
    process = AppProcess("--headless")
    process.wait_ready()
    try:
        assert process.interrupt() < 2.0
        assert process.process.returncode == 0
    finally:
        process.stop()


def test_token_is_required_when_given():
    process = AppProcess("--headless", "--token", "s3cret")
    process.wait_ready()
    try:
        assert httpx.get(f"{process.url}/api/state").status_code == 401
        assert httpx.get(f"{process.url}/api/state", headers={"Authorization": "Bearer wrong"}).status_code == 401
        assert httpx.get(f"{process.url}/api/state", headers={"Authorization": "Bearer s3cret"}).status_code == 200
    finally:
        process.stop()


def test_binding_beyond_loopback_needs_a_token():
    process = AppProcess("--headless", "--host", "0.0.0.0", env={"COBOT_TOKEN": ""})
    process.process.wait(timeout=60)
    assert process.process.returncode == 2
    assert "--token" in process.output()


def test_tune_study_runs_in_the_background_and_its_point_applies(client):
    assert client.post("/api/tune", json={"trials": 0}).status_code == 422
    assert client.post("/api/tune", json={"trials": 8, "colour": 1}).status_code == 422
    assert client.get("/api/tune/nope").status_code == 404
    created = client.post("/api/tune", json={"trials": 8})
    assert created.status_code == 201
    job_id = created.json()["id"]
    deadline = time.monotonic() + 120
    while (status := client.get(f"/api/tune/{job_id}").json())["state"] == "running":
        assert time.monotonic() < deadline, "the study did not finish"
        time.sleep(0.5)
    assert status["state"] == "done" and status["done"] == 8
    assert status["pareto"] and status["best"] is not None
    applied = client.patch("/api/params", json=status["best"]["patch"]).json()
    assert applied["manipulability"]["alpha"] == pytest.approx(status["best"]["params"]["manipulability.alpha"])
    assert client.get("/api/health").json()["status"] == "ok"
