"""The server's guarantees under bad input and misuse: each test names the one it checks.

Most go through the real app on a free loopback port (tests/app_server.py); the rules
themselves (token buckets, origins, strict JSON, the stale human's period) also in-process.
"""

import asyncio
import json
import socket
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from app import token_check
from app.api import create_api
from app.api.limits import MAX_CLIENTS, Limits, TokenBuckets
from app.api.state_feed import StateFeed
from app.api.strict_json import finite, to_json
from app.loop import ControlLoop
from app.origin import OriginPolicy
from app.session import Session
from solver import scenario
from solver.person import RADII
from tests.app_server import AppProcess
from tests.conftest import wait_for

pytestmark = pytest.mark.slow

TOKEN = "s3cret-token"
OBSTACLE = {"shape": "sphere", "center": [0.6, -0.5, 0.3], "radius": 0.05}
HUMAN = {"eye": [0.9, -0.6, 0.4], "gaze": [-1.0, 0.3, -0.3]}


@pytest.fixture(scope="module")
def limited():
    """A server with a small write rate (to reach it quickly) and a token."""
    process = AppProcess(
        "--headless", "--scenario", "s1-vertical", "--rate-limit", "5", "--rate-burst", "10", "--token", TOKEN
    )
    process.wait_ready()
    yield process
    process.stop()


# -- the stale human -----------------------------------------------------------------------


def test_human_data_goes_stale_after_its_timeout_and_fresh_data_brings_it_back(client):
    client.post("/api/scenario", json={"name": "s1-vertical"})  # no obstacles
    assert client.patch("/api/params", json={"human": {"beta": 1000.0}}).status_code == 200
    ee = np.array(client.get("/api/state").json()["ee"]["position"])
    eye = (ee + [0.4, -0.2, 0.0]).tolist()  # the head 45 cm out in front of the hand, away from the arm
    put = client.put("/api/human", json={"eye": eye, "gaze": [0.0, 0.0, -1.0], "timeout": 0.3})
    assert put.status_code == 200 and put.json()["timeout"] == 0.3

    fresh = client.get("/api/state").json()
    assert fresh["human"]["stale"] is False and fresh["human"]["timeout"] == 0.3
    assert fresh["metrics"]["min_obstacle_distance"] is None  # s1 has no obstacles

    assert wait_for(lambda: client.get("/api/state").json()["metrics"]["min_obstacle_distance"] is not None)
    stale = client.get("/api/state").json()
    assert stale["human"]["stale"] is True and stale["human"]["age_s"] > 0.3
    assert stale["human"]["obstacles"] == [  # without a body, the person is the head sphere
        {"id": "person.head", "shape": "capsule", "a": eye, "b": eye, "radius": RADII["head"]}
    ]
    assert client.get("/api/params").json()["human"]["beta"] == 1000.0  # the weight stands, the term is off
    distance = stale["metrics"]["min_obstacle_distance"]
    hand_to_sphere = np.linalg.norm(np.array(stale["ee"]["position"]) - eye) - RADII["head"]
    assert distance is not None and distance <= hand_to_sphere + 1e-6  # the arm is measured to the sphere
    assert client.get("/api/obstacles").json() == []  # it is not one of the user's obstacles
    # The compiled loop's own periods (their rows are the history; the state's metrics are measured
    # again in Python from its q) have the sphere in their scene.
    assert client.get("/api/health").json()["loop"] == "compiled"

    def loop_distances() -> list[float | None]:
        history = client.get("/api/history", params={"seconds": 1}).json()
        return [d for t, d in zip(history["t"], history["min_obstacle_distance"], strict=True) if t > stale["t"]]

    # The periods it ran before the next housekeeping wrote it the scene may not have it; from then on, all do.
    assert wait_for(lambda: len([d for d in loop_distances() if d is not None]) >= 10), loop_distances()
    measured = loop_distances()
    first = next(k for k, d in enumerate(measured) if d is not None)
    assert None not in measured[first:], measured
    assert max(measured[first:]) <= hand_to_sphere + 0.05  # to the sphere, as the arm moved on a few periods

    again = client.put("/api/human", json={"eye": eye, "gaze": [0.0, 0.0, -1.0], "timeout": 0.3})
    assert again.status_code == 200
    back = client.get("/api/state").json()
    assert back["human"]["stale"] is False and back["human"]["age_s"] < 0.3
    assert wait_for(lambda: client.get("/api/state").json()["metrics"]["min_obstacle_distance"] is None)


def test_human_without_a_timeout_never_goes_stale(client):
    assert client.put("/api/human", json=HUMAN).json() == HUMAN  # no timeout key: as before
    assert wait_for(lambda: client.get("/api/state").json()["human"]["age_s"] > 0.3)
    human = client.get("/api/state").json()["human"]
    assert human["stale"] is False and human["timeout"] is None and human["age_s"] > 0.3


@pytest.mark.parametrize("timeout", [0, -1, 1e9, "soon", None])
def test_bad_timeouts_are_rejected(client, timeout):
    before = client.get("/api/human").json()
    body = {**HUMAN, "timeout": timeout}
    response = client.put("/api/human", json=body)
    if timeout is None:  # null is "no timeout"
        assert response.status_code == 200
        return
    assert response.status_code == 422 and "timeout" in response.text
    assert client.get("/api/human").json() == before


def test_a_stale_human_turns_the_gaze_term_off_and_becomes_an_obstacle_in_the_period():
    """In-process: the Period the controller gets, before and after the timeout."""
    session = Session(scenario.read("s4-gaze"))
    periods = []
    step = session.controller.step
    session.controller.step = lambda q, period: periods.append(period) or step(q, period)
    session.set_human(HUMAN["eye"], HUMAN["gaze"], timeout=0.05)
    session.tick()
    assert periods[-1].human is not None and [o.id for o in periods[-1].obstacles] == []
    assert "gaze_point" in session.last.info  # the gaze term ran
    version = session.version
    assert wait_for(lambda: session.state()["human"]["stale"])  # 50 ms on the clock, however late
    session.tick()
    assert periods[-1].human is None
    (sphere,) = periods[-1].obstacles  # without a body, the head sphere (tests/test_person_app.py: a body)
    assert sphere.id == "person.head" and sphere.radius == RADII["head"]
    np.testing.assert_allclose([sphere.a, sphere.b], [HUMAN["eye"]] * 2)
    assert "gaze_point" not in session.last.info  # the gaze term did not run
    snapshot = session.snapshot()
    assert snapshot.human_stale and snapshot.version > version  # the viewer redraws, as a keep-out volume
    session.set_human(HUMAN["eye"], HUMAN["gaze"])  # the GUI's head: no timeout
    session.tick()
    assert periods[-1].human is not None and periods[-1].obstacles == []
    assert not session.snapshot().human_stale


# -- finite numbers everywhere ---------------------------------------------------------------

NON_FINITE_BODIES = [
    ("PATCH", "/api/params", '{"q_weight": NaN}'),
    ("PATCH", "/api/params", '{"collision": {"d_i": Infinity}}'),
    ("POST", "/api/obstacles", '{"shape": "sphere", "center": [0, NaN, 0], "radius": 0.1}'),
    ("POST", "/api/obstacles", '{"shape": "sphere", "center": [0, 0, 0], "radius": 1e999}'),
    ("PUT", "/api/obstacles/ball", '{"shape": "sphere", "center": [0, 0, -Infinity], "radius": 0.1}'),
    ("PUT", "/api/human", '{"eye": [NaN, 0, 0], "gaze": [1, 0, 0]}'),
    ("PUT", "/api/human", '{"eye": [0, 0, 0], "gaze": [1, 0, 0], "timeout": NaN}'),
    ("POST", "/api/scenario", '{"name": "x", "q0": [0, 0, 0, NaN, 0, 0, 0], "trajectory": {}}'),
    (
        "POST",
        "/api/scenario",
        '{"name": "x", "q0": [0.3, -0.4, -0.8, 1.2, 0.5, 1.0, 0.0], "dt": Infinity,'
        ' "trajectory": {"duration": 1, "goal": {"offset": [0, 0, 0.1]}}}',
    ),
    (
        "POST",
        "/api/run",
        '{"name": "x", "q0": [0.3, -0.4, -0.8, 1.2, 0.5, 1.0, 0.0],'
        ' "trajectory": {"duration": 1, "goal": {"offset": [0, NaN, 0.1]}}}',
    ),
    (
        "POST",
        "/api/run",
        '{"name": "x", "q0": [0.3, -0.4, -0.8, 1.2, 0.5, 1.0, 0.0], "manipulability": {"alpha": -Infinity},'
        ' "trajectory": {"duration": 1, "goal": {"offset": [0, 0, 0.1]}}}',
    ),
]


@pytest.mark.parametrize("method,path,text", NON_FINITE_BODIES)
def test_non_finite_numbers_are_rejected_on_every_route(client, method, path, text):
    client.post("/api/scenario", json={"name": "s3-obstacle-elbow"})  # has obstacle "ball"
    before = (client.get("/api/params").json(), client.get("/api/obstacles").json(), client.get("/api/human").json())
    response = client.request(method, path, content=text, headers={"content-type": "application/json"})
    assert response.status_code == 422, response.text
    assert (client.get("/api/params").json(), client.get("/api/obstacles").json(), client.get("/api/human").json()) == (
        before
    )


@pytest.mark.parametrize("seconds", ["nan", "inf", "-inf", "1e999", "NaN"])
def test_non_finite_query_parameters_are_rejected(client, seconds):
    assert client.get("/api/history", params={"seconds": seconds}).status_code == 422


def test_positions_beyond_the_workspace_are_rejected(client):
    far = client.post("/api/obstacles", json={**OBSTACLE, "center": [1e300, 0, 0]})
    assert far.status_code == 422 and "center" in far.text
    assert client.put("/api/human", json={"eye": [0, 0, 1e6], "gaze": [1, 0, 0]}).status_code == 422
    body = json.loads((scenario.SCENARIOS / "s1-vertical.json").read_text())
    body["trajectory"]["goal"] = {"offset": [0.0, 1e300, 0.0]}  # finite, but beyond the workspace
    for path in ("/api/scenario", "/api/run"):  # ProxQP would spend ~1 s on each period
        response = client.post(path, json=body)
        assert response.status_code == 422 and "trajectory.goal.offset" in response.text


def test_a_live_scenario_needs_a_period_the_loop_can_run(client):
    client.post("/api/scenario", json={"name": "s3-obstacle-elbow"})
    for dt in (1e-6, 0.5):
        body = {**json.loads((scenario.SCENARIOS / "s1-vertical.json").read_text()), "dt": dt}
        response = client.post("/api/scenario", json=body)
        assert response.status_code == 422 and "dt" in response.text
    assert client.get("/api/state").json()["scenario"] == "s3-obstacle-elbow"  # unchanged
    assert client.post("/api/run", json={**body, "dt": 0.05}).status_code == 200  # offline: any dt


def test_deeply_nested_bodies_are_refused_without_a_server_error(client):
    for depth in (40, 5000):
        text = '{"name": "x", "q0": ' + "[" * depth + "]" * depth + ', "trajectory": {}}'
        response = client.post("/api/scenario", content=text, headers={"content-type": "application/json"})
        assert 400 <= response.status_code < 500, (depth, response.status_code)


def test_the_state_feed_encodes_once_per_tick_for_all_clients_and_caps_them():
    reads = []

    async def scenario() -> None:
        feed = StateFeed(lambda: reads.append(1) or {"n": len(reads), "x": float("nan")}, hz=100.0, max_clients=3)
        assert all(feed.join() for _ in range(3)) and not feed.join()  # the fourth is refused
        texts = await asyncio.gather(*(feed.next(0) for _ in range(3)))
        assert len({text for _, text in texts}) == 1 and json.loads(texts[0][1])["x"] is None
        sequence, _ = texts[0]
        await asyncio.sleep(0.1)  # a slow client skips to the newest state
        newer, _ = await feed.next(sequence)
        assert newer > sequence + 1
        for _ in range(3):
            feed.leave()
        await asyncio.sleep(0.05)
        stopped = len(reads)
        await asyncio.sleep(0.05)
        assert len(reads) == stopped  # nobody listens: nothing is read or encoded
        await feed.stop()
        return feed.sequence

    ticks = asyncio.run(scenario())
    # One read per tick for all three clients, not one per client: counted in ticks, not in wall time
    assert len(reads) == ticks


def test_responses_are_strict_json():
    assert finite({"a": [1.0, float("nan"), {"b": float("inf")}], "c": (float("-inf"),)}) == {
        "a": [1.0, None, {"b": None}],
        "c": [None],
    }
    assert to_json({"x": float("nan")}) == '{"x":null}'


# -- body size ---------------------------------------------------------------------------------


def test_a_body_over_the_limit_gets_413_without_being_read(client):
    limit = Limits().max_body_bytes
    big = '{"name": "' + "x" * (limit + 10) + '"}'
    response = client.post("/api/scenario", content=big, headers={"content-type": "application/json"})
    assert response.status_code == 413
    just_under = '{"description": "' + "x" * (limit - 100) + '"}'
    assert client.post(
        "/api/scenario", content=just_under, headers={"content-type": "application/json"}
    ).status_code == (422)  # read, and refused for what it says


def test_a_chunked_body_over_the_limit_gets_413(client):
    limit = Limits().max_body_bytes

    def chunks():
        yield b'{"name": "'
        for _ in range(limit // 1024 + 2):
            yield b"x" * 1024
        yield b'"}'

    response = client.post("/api/scenario", content=chunks(), headers={"content-type": "application/json"})
    assert response.status_code == 413
    assert client.get("/api/health").json()["status"] == "ok"


def test_a_declared_length_over_the_limit_is_refused_before_the_body_is_sent(app):
    """The server answers 413 from the headers alone: the client never sends the 1 GB."""
    with socket.create_connection(("127.0.0.1", app.api_port), timeout=10) as s:
        s.sendall(
            b"POST /api/scenario HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
            b"Content-Length: 1000000000\r\n\r\n{"
        )
        reply = s.recv(4096).decode()
    assert reply.startswith("HTTP/1.1 413")


# -- rate limit ----------------------------------------------------------------------------------


def test_writes_beyond_the_rate_get_429_with_retry_after_and_then_recover(limited):
    with httpx.Client(base_url=limited.url, timeout=10, headers={"Authorization": f"Bearer {TOKEN}"}) as c:
        codes, retry_after = [], None
        for _ in range(20):  # burst 10, 5/s: the burst is spent within these
            response = c.patch("/api/params", json={"q_weight": 1.0})
            codes.append(response.status_code)
            if response.status_code == 429:
                retry_after = response.headers["retry-after"]
        assert codes[:10] == [200] * 10 and 429 in codes and set(codes) <= {200, 429}, codes
        assert retry_after is not None and int(retry_after) >= 1
        assert all(c.get("/api/state").status_code == 200 for _ in range(30))  # reads are not limited
        time.sleep(int(retry_after))
        assert c.patch("/api/params", json={"q_weight": 1.0}).status_code == 200
        assert c.get("/api/health").json()["status"] == "ok"


def test_token_buckets_refill_at_their_rate():
    now = [0.0]
    buckets = TokenBuckets(rate=10.0, burst=3, clock=lambda: now[0])
    assert [buckets.take("a") for _ in range(3)] == [0.0, 0.0, 0.0]
    assert buckets.take("a") == pytest.approx(0.1)
    assert buckets.take("b") == 0.0  # per client
    now[0] += 0.1
    assert buckets.take("a") == 0.0 and buckets.take("a") > 0
    now[0] += 100.0
    assert [buckets.take("a") for _ in range(3)] == [0.0] * 3  # refilled to the burst, no more
    assert buckets.take("a") > 0


def test_token_buckets_forget_idle_clients():
    now = [0.0]
    buckets = TokenBuckets(rate=10.0, burst=2, clock=lambda: now[0])
    for i in range(MAX_CLIENTS):
        buckets.take(f"10.0.{i // 256}.{i % 256}")
    now[0] += 1.0  # every bucket has refilled: forgetting them changes nothing
    buckets.take("late")
    buckets.take("later")
    assert len(buckets) <= 2


def test_limits_are_checked():
    for bad in ({"rate": -1}, {"rate": float("nan")}, {"burst": 0}, {"max_body_bytes": 0}):
        with pytest.raises(ValueError):
            Limits(**bad)
    assert Limits(rate=0, burst=0).rate == 0  # no limit


# -- origin ----------------------------------------------------------------------------------


def test_the_websockets_refuse_a_foreign_origin_at_their_handshake(app):
    for path in ("/api/stream", "/api/tracker"):
        with pytest.raises(InvalidStatus) as refused:
            connect(f"ws://127.0.0.1:{app.api_port}{path}", origin="http://evil.example", open_timeout=10)
        assert refused.value.response.status_code == 403, path
    url = f"ws://127.0.0.1:{app.api_port}/api/stream"
    for origin in (None, f"http://127.0.0.1:{app.viser_port}", "http://localhost:8080"):
        with connect(url, origin=origin) as websocket:
            assert "q" in json.loads(websocket.recv(timeout=5))


def test_browser_writes_from_a_foreign_origin_get_403(client, app):
    foreign = client.post("/api/control", json={"action": "play"}, headers={"origin": "http://evil.example"})
    assert foreign.status_code == 403
    rebound = client.post(  # DNS rebinding: Origin and Host both the attacker's name
        "/api/control", json={"action": "play"}, headers={"origin": "http://evil.example:1", "host": "evil.example:1"}
    )
    assert rebound.status_code == 403
    same = client.post("/api/control", json={"action": "play"}, headers={"origin": app.url})
    assert same.status_code == 200
    assert client.get("/api/state", headers={"origin": "http://evil.example"}).status_code == 200  # reads: CORS


def test_origin_policy():
    policy = OriginPolicy("127.0.0.1")
    assert policy.allows(None)
    for origin in ("http://127.0.0.1:8080", "http://localhost:3000", "http://[::1]:8000", "http://127.0.0.2"):
        assert policy.allows(origin), origin
    for origin in ("http://evil.example", "null", "file://", "http://127.0.0.1.evil.example", "garbage"):
        assert not policy.allows(origin), origin
    assert not policy.allows("http://evil.example", "evil.example:8000")  # a name is never taken from Host
    wide = OriginPolicy("0.0.0.0", ["robot.lab"])
    assert wide.allows("http://192.168.1.5:8080", "192.168.1.5:8000")  # the IP the request went to
    assert not wide.allows("http://192.168.1.6:8080", "192.168.1.5:8000")
    assert wide.allows("http://robot.lab:8080") and not wide.allows("http://0.0.0.0:8080")
    assert OriginPolicy("10.0.0.2").allows("http://10.0.0.2:8080")


# -- the token -----------------------------------------------------------------------------------


def past_the_rate(method: str, url: str, body: dict, headers: dict) -> httpx.Response:
    """The request's answer once the write rate lets it through (limited's 5 writes a second come
    first, whatever the token), waiting as its Retry-After says."""
    while (response := httpx.request(method, url, json=body, headers=headers)).status_code == 429:
        time.sleep(int(response.headers["retry-after"]))
    return response


def test_the_token_is_compared_exactly(limited):
    url, authorized = limited.url, {"Authorization": f"Bearer {TOKEN}"}
    params = httpx.get(f"{url}/api/params", headers=authorized).json()
    for header in (None, f"Bearer {TOKEN[:-1]}", f"Bearer {TOKEN}x", f"bearer {TOKEN}", TOKEN, f"Bearer  {TOKEN}"):
        headers = {"Authorization": header} if header else {}
        assert httpx.get(f"{url}/api/state", headers=headers).status_code == 401, header
        for method, path, body in (
            ("PATCH", "/api/params", {"q_weight": params["q_weight"] + 1.0}),
            ("POST", "/api/obstacles", OBSTACLE),
            ("PUT", "/api/human", HUMAN),
            ("POST", "/api/control", {"action": "reset"}),
        ):
            write = past_the_rate(method, f"{url}{path}", body, headers)
            assert write.status_code == 401, (header, method, path)
    assert httpx.get(f"{url}/api/state", headers=authorized).status_code == 200
    assert httpx.get(f"{url}/api/params", headers=authorized).json() == params
    assert httpx.get(f"{url}/api/obstacles", headers=authorized).json() == []
    assert httpx.get(f"{url}/api/human", headers=authorized).json().get("eye") != HUMAN["eye"]
    ws = f"ws://127.0.0.1:{limited.api_port}"
    for path in ("/api/stream", "/api/tracker"):  # the websockets: refused at their handshake
        with pytest.raises(InvalidStatus) as refused:
            connect(f"{ws}{path}?token=wrong", open_timeout=10)
        assert refused.value.response.status_code == 403, path
    with connect(f"{ws}/api/stream?token={TOKEN}") as websocket:
        assert "q" in json.loads(websocket.recv(timeout=5))


def test_the_token_comparison_is_constant_time(monkeypatch):
    """Every check goes through hmac.compare_digest (its time does not depend on where bytes differ)."""
    calls = []
    real = token_check.hmac.compare_digest
    monkeypatch.setattr(token_check.hmac, "compare_digest", lambda a, b: calls.append((a, b)) or real(a, b))
    session = Session(scenario.read("s1-vertical"))
    transport = httpx.ASGITransport(create_api(session, ControlLoop(session), token=TOKEN))

    async def requests() -> list[int]:
        async with httpx.AsyncClient(transport=transport, base_url="http://127.0.0.1") as client:
            return [
                (await client.get("/api/state", headers={"Authorization": header})).status_code
                for header in ("Bearer nope", f"Bearer {TOKEN}")
            ]

    assert asyncio.run(requests()) == [401, 200]
    assert (b"Bearer nope", f"Bearer {TOKEN}".encode()) in calls and len(calls) >= 2


# -- processes ----------------------------------------------------------------------------------


def children(pid: int) -> list[int]:
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def test_a_killed_server_leaves_no_offline_run_worker_behind():
    process = AppProcess("--headless", "--scenario", "s1-vertical")
    process.wait_ready()
    try:
        assert httpx.post(f"{process.url}/api/run", json={"name": "s1-vertical"}, timeout=60).status_code == 200
        workers = [p for p in children(process.process.pid) if b"spawn_main" in Path(f"/proc/{p}/cmdline").read_bytes()]
        assert workers
    finally:
        process.stop()  # SIGKILL: no shutdown hook runs
    assert wait_for(lambda: not any(Path(f"/proc/{p}").exists() for p in workers), timeout=5.0), workers


# -- the loop survived all of it ---------------------------------------------------------------


def test_the_loop_still_runs_and_nothing_faulted(client):
    health = client.get("/api/health").json()
    assert health["status"] == "ok" and health["loop_hz"] > 0
    assert client.get("/api/state").json()["faults"] == 0
