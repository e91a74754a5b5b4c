"""A tracker's person in the live app (docs/api.md): bodies through ``PUT /api/human`` and
``WS /api/tracker`` feed the person's estimate, which the controller sees; ``python -m app.tracker``
streams a recording; jumps are refused and counted; a drag restarts the estimate.

Against the real app (tests/app_server.py) where the path goes through the network; in-process
where what the controller is given matters (the Period each step gets).
"""

import json
import socket
import subprocess
import sys
import time

import httpx
import numpy as np
import pytest
import viser
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from app import person_pose
from app.loop import ControlLoop
from app.session import Session
from app.tracker import STILL_EYE, STILL_GAZE, Source
from app.tuning import Tuner
from app.view import Viewer
from solver import scenario
from solver.person import JOINTS
from tests.app_server import ROOT, AppProcess

STILL = {"eye": list(STILL_EYE), "gaze": list(STILL_GAZE)}
STILL_BODY = person_pose.standing_body(STILL)
RATE = 30.0  # [Hz] the tracker's
TOKEN = "tracker-test-token"


def until(condition, timeout: float = 10.0, what: str = "the condition"):
    """Polls ``condition`` until it returns something truthy (returned), or fails after ``timeout`` [s]."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.02)
    pytest.fail(f"{what} did not happen within {timeout} s")


def noisy_still(rng: np.random.Generator, noise: float = 0.01) -> dict:
    body = {name: (np.asarray(p) + rng.normal(0.0, noise, 3)).tolist() for name, p in STILL_BODY.items()}
    return {**STILL, "body": body, "timeout": 1.0}


def health(client: httpx.Client) -> dict:
    return client.get("/api/health").json()


def ws_url(app: AppProcess, query: str = "") -> str:
    return f"ws://127.0.0.1:{app.api_port}/api/tracker{query}"


@pytest.fixture
def ssm(client):
    """Speed and separation monitoring on, for one test."""
    assert client.patch("/api/params", json={"ssm": {"enabled": True}}).status_code == 200
    yield
    client.patch("/api/params", json={"ssm": {"enabled": False}})


# -- a person standing still, with noise -------------------------------------------------------


@pytest.mark.parametrize("path", ["put", "websocket"])
def test_a_still_person_with_1_cm_of_noise_reads_still_and_stops_nothing(app, client, ssm, path):
    rng = np.random.default_rng(7)
    client.put("/api/human", json=STILL)  # no body: the estimate restarts
    before = health(client)
    speeds, separations = [], []
    websocket = connect(ws_url(app)) if path == "websocket" else None
    start = time.monotonic()
    try:
        for k in range(int(3.0 * RATE)):  # 3 s at 30 Hz, each message on its own deadline
            time.sleep(max(0.0, start + k / RATE - time.monotonic()))
            message = {**noisy_still(rng), "t": time.time()}
            if websocket is None:
                assert client.put("/api/human", json=message).status_code == 200
            else:
                websocket.send(json.dumps(message))
            if k >= RATE // 2:  # after the first half second: the filter has settled
                estimate = client.get("/api/human").json()["estimate"]
                speeds.append(estimate["speed"])
                separations.append(client.get("/api/state").json()["metrics"]["separation"])
        if websocket is not None:
            with pytest.raises(TimeoutError):  # answered only on error
                websocket.recv(timeout=0.2)
    finally:
        if websocket is not None:
            websocket.close()
    after = health(client)
    p95 = float(np.percentile(speeds, 95))
    assert p95 <= 0.1, f"the still person's estimated speed reads {p95:.3f} m/s (p95)"
    assert min(s for s in separations if s is not None) > 0.3  # beyond reach all along
    assert after["protective_stops"] == before["protective_stops"]
    assert after["fallback_periods"] == before["fallback_periods"]
    assert after["tracker_rejected"] == before["tracker_rejected"]


# -- python -m app.tracker ---------------------------------------------------------------------


def test_the_tracker_client_streams_a_clip_that_moves_the_person(app, client):
    client.put("/api/human", json=STILL)
    offset, yaw = [1.6, -0.9, -0.2], 180.0
    command = [sys.executable, "-m", "app.tracker", "mocap:walk", "--url", app.url, "--rate", "30"]
    command += ["--offset", *map(str, offset), "--yaw", str(yaw), "--duration", "1.5"]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "sent" in done.stdout and "0 refused" in done.stdout
    source = Source("mocap:walk", np.array(offset), yaw)  # the client's own view of the recording
    end = source.pose(source.duration)["body"]
    body = client.get("/api/human").json()["body"]
    assert set(body) == set(JOINTS)
    for name in JOINTS:  # the recording's last frame, as sent
        np.testing.assert_allclose(body[name], end[name], atol=1e-9)
    assert np.linalg.norm(np.subtract(body["pelvis"], offset)) > 0.8  # it walked (about 1.3 m)
    assert "estimate" in client.get("/api/human").json()


def test_the_tracker_client_help_exits_0():
    done = subprocess.run([sys.executable, "-m", "app.tracker", "--help"], cwd=ROOT, capture_output=True, timeout=60)
    assert done.returncode == 0 and b"--latency" in done.stdout


# -- refusals ----------------------------------------------------------------------------------


def test_a_joint_jumping_1_m_is_refused_and_counted(client):
    rng = np.random.default_rng(3)
    client.put("/api/human", json=STILL)
    t0 = time.time()
    for k in range(10):
        assert client.put("/api/human", json={**noisy_still(rng), "t": t0 + k / RATE}).status_code == 200
    before = health(client)["tracker_rejected"]
    jumped = noisy_still(rng)
    jumped["body"]["wrist_left"] = np.add(jumped["body"]["wrist_left"], [1.0, 0.0, 0.0]).tolist()
    assert client.put("/api/human", json={**jumped, "t": t0 + 10 / RATE}).status_code == 200
    got = client.get("/api/human").json()
    assert got["body"]["wrist_left"] == jumped["body"]["wrist_left"]  # the data as given
    estimate = got["estimate"]
    assert estimate["refused"] == {"wrist_left": "jump"} and estimate["rejected"]["jump"] == 1
    assert np.linalg.norm(np.subtract(estimate["positions"]["wrist_left"], STILL_BODY["wrist_left"])) < 0.1
    assert health(client)["tracker_rejected"] == before + 1


BAD_MESSAGES = [
    ({**STILL, "gaze": [0, 0, 0]}, "gaze"),
    ({**STILL, "body": {**STILL_BODY, "knee_left": [1.0, -0.9, 0.0]}}, "knee_left"),
    ({**STILL, "t": "soon"}, "t"),
    ({"gaze": STILL["gaze"]}, "eye"),
]


def test_the_websocket_answers_a_bad_message_naming_the_field_and_goes_on(app, client):
    client.put("/api/human", json=STILL)
    with connect(ws_url(app)) as websocket:
        for message, field in BAD_MESSAGES:
            websocket.send(json.dumps(message))
            answer = json.loads(websocket.recv(timeout=5))
            assert field in json.dumps(answer["detail"]), (field, answer)
        websocket.send("{not json")
        assert "detail" in json.loads(websocket.recv(timeout=5))
        moved = {**STILL, "eye": np.add(STILL["eye"], [0.0, 0.1, 0.0]).tolist()}
        websocket.send(json.dumps(moved))  # still open: a good message is taken in
        until(lambda: client.get("/api/human").json()["eye"] == moved["eye"], what="the good message")
    assert client.get("/api/human").json()["gaze"] == STILL["gaze"]


def test_the_websocket_needs_the_token_at_its_handshake():
    guarded = AppProcess("--headless", "--scenario", "s1-vertical", "--token", TOKEN)
    try:
        guarded.wait_ready()
        for query, headers in [("", {}), ("?token=wrong", {}), ("", {"Authorization": "Bearer wrong"})]:
            with pytest.raises(InvalidStatus) as refused:
                connect(ws_url(guarded, query), additional_headers=headers, open_timeout=5)
            assert refused.value.response.status_code == 403
        auth = {"Authorization": f"Bearer {TOKEN}"}
        for query, headers in [(f"?token={TOKEN}", {}), ("", auth)]:
            with connect(ws_url(guarded, query), additional_headers=headers, open_timeout=5) as websocket:
                websocket.send(json.dumps({**STILL, "body": STILL_BODY}))
        human = until(lambda: httpx.get(f"{guarded.url}/api/human", headers=auth).json().get("estimate"))
        assert human["positions"].keys() == STILL_BODY.keys()
    finally:
        guarded.stop()


# -- what the controller sees; a drag --------------------------------------------------------


def periods_of(session: Session) -> list:
    periods = []
    step = session.controller.step
    session.controller.step = lambda q, period: periods.append(period) or step(q, period)
    return periods


def walking(session: Session, speed: float, frames: int, t0: float) -> None:
    """Feeds ``frames`` bodies walking along +y at ``speed`` [m/s], stamped 1/RATE apart from ``t0``."""
    for k in range(frames):
        offset = [0.0, speed * k / RATE, 0.0]
        body = {name: np.add(p, offset).tolist() for name, p in STILL_BODY.items()}
        session.set_human(np.add(STILL["eye"], offset).tolist(), STILL["gaze"], None, body, t=t0 + k / RATE)


def test_the_controller_sees_the_estimate_and_a_drag_restarts_it():
    session = Session(scenario.read("s4-gaze"))
    periods = periods_of(session)
    walking(session, 0.5, 30, time.time() - 1.0)  # the last second, at 0.5 m/s
    session.tick()
    human = periods[-1].human
    assert human.body.velocities is not None
    assert human.body.velocities["pelvis"][1] == pytest.approx(0.5, abs=0.1)
    assert human.uncertainty > 0
    assert session.state()["human"]["velocity"][1] == pytest.approx(0.5, abs=0.1)
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    try:
        viewer = Viewer(server, session, ControlLoop(session), Tuner(session))
        position, wxyz = person_pose.frame(session.human_pose())
        viewer._person_moved(position + [0.5, 0.0, 0.0], wxyz)  # dragged 50 cm along +x
    finally:
        server.stop()
    assert "estimate" not in session.human_data()
    session.tick()
    human = periods[-1].human
    assert human.velocity is None and human.uncertainty == 0.0  # no velocity spike: placed, still
    assert human.body.velocities is None
    np.testing.assert_allclose(human.body.joints["pelvis"], np.add(position, [0.5, 0.0, 0.0]), atol=1e-9)
    assert session.state()["human"]["velocity"] is None


def test_a_played_clip_feeds_the_estimate_and_ends_placed():
    session = Session(scenario.read("s4-gaze"))
    session.set_body(True)
    session.play_clip("mocap:walk")
    assert session.state()["human"]["clip"] == "mocap:walk"
    until(lambda: session.tick() or session.human_data().get("estimate", {}).get("speed", 0) > 0.3, what="a walk")
    until(lambda: session.tick() or session.state()["human"]["clip"] is None, what="the clip's end")
    assert "estimate" not in session.human_data()
