"""With ``--token``, no port the app opens sends or accepts anything without it; with it, everything works.

The real app (3D page included) on free loopback ports; every TCP port its processes listen on
is found from /proc, so a port the app opened that nobody knew of would be probed too.
"""

import hmac
import select
import time
from pathlib import Path

import httpx
import pytest
import viser
from starlette.routing import WebSocketRoute
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from app import viser_guard
from app.api import create_api
from app.api.limits import WRITE_METHODS
from app.loop import ControlLoop
from app.origin import OriginPolicy
from app.session import Session
from app.token_check import TOKEN_COOKIE, TokenCheck
from solver import scenario
from tests.app_server import AppProcess, free_port

TOKEN = "t0ken/with spaces&symbols"  # exercises the quoting of the link and the cookie
QUOTED = "t0ken%2Fwith%20spaces%26symbols"
VISER_PROTOCOL = f"viser-v{viser.__version__}"
WRONG = [
    {},
    {"Authorization": f"Bearer {TOKEN}x"},
    {"Authorization": TOKEN},
    {"Cookie": f"{TOKEN_COOKIE}=wrong"},
    {"Cookie": f"{TOKEN_COOKIE}={QUOTED}x"},
]
API_ROUTES = ["/api/state", "/api/params", "/api/obstacles", "/api/human", "/api/health", "/api/history"]
PAGES = ["/index.html", "/docs", "/redoc", "/openapi.json", "/static/style.css", "/static-offline-docs/swagger-ui.css"]


@pytest.fixture(scope="module")
def guarded():
    process = AppProcess("--scenario", "s1-vertical", "--token", TOKEN)
    process.wait_ready(headers={"Authorization": f"Bearer {TOKEN}"})
    wait_for_viser(process.viser_port)
    yield process
    process.stop()


def wait_for_viser(port: int, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            httpx.get(f"http://127.0.0.1:{port}/", timeout=2)
            return
        except httpx.HTTPError:
            time.sleep(0.2)
    raise TimeoutError("the 3D page did not start")


def descendants(pid: int) -> list[int]:
    """``pid`` and every process under it (the offline-run worker, if one started)."""
    parents = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            parents[int(stat.parent.name)] = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError):
            continue
    found, frontier = [pid], [pid]
    while frontier:
        frontier = [child for child, parent in parents.items() if parent in frontier]
        found += frontier
    return found


def listening_ports(pid: int) -> set[int]:
    """TCP ports in LISTEN state (IPv4 and IPv6) held by ``pid`` or its descendants."""
    inodes = set()
    for process in descendants(pid):
        for fd in Path(f"/proc/{process}/fd").glob("*"):
            try:
                target = fd.readlink().as_posix()
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    ports = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A" and fields[9] in inodes:  # 0A: LISTEN
                ports.add(int(fields[1].rsplit(":", 1)[1], 16))
    return ports


def raw_get(port: int, path: str, headers: dict) -> bytes:
    """Every byte the server sends to a plain GET (it closes the connection or goes quiet)."""
    import socket

    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        lines = [f"GET {path} HTTP/1.1", f"Host: 127.0.0.1:{port}", "Connection: close"]
        lines += [f"{k}: {v}" for k, v in headers.items()]
        s.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        received = b""
        while select.select([s], [], [], 5)[0]:
            chunk = s.recv(65536)
            if not chunk:
                break
            received += chunk
    return received


def websocket_messages(url: str, headers: dict, subprotocol: str | None = VISER_PROTOCOL) -> list:
    """The messages a websocket receives within 3 s; [] when its handshake is refused or it is closed."""
    messages = []
    try:
        with connect(
            url,
            subprotocols=[subprotocol] if subprotocol else None,
            additional_headers=headers,
            open_timeout=10,
        ) as websocket:
            deadline = time.monotonic() + 3
            while time.monotonic() < deadline:
                try:
                    messages.append(websocket.recv(timeout=max(0.01, deadline - time.monotonic())))
                except TimeoutError:
                    break
    except (InvalidStatus, ConnectionClosed, ConnectionRefusedError):
        pass
    return messages


# -- without the token: nothing, on every port ----------------------------------------------------


def test_the_app_listens_on_its_two_ports_only(guarded):
    assert listening_ports(guarded.process.pid) == {guarded.api_port, guarded.viser_port}


@pytest.mark.parametrize("headers", WRONG, ids=["none", "bearer+x", "no-scheme", "cookie-wrong", "cookie+x"])
def test_every_listening_port_sends_nothing_without_the_token(guarded, headers):
    ports = listening_ports(guarded.process.pid)
    assert {guarded.api_port, guarded.viser_port} <= ports
    for port in ports:
        for path in ["/", "/?token=wrong", *PAGES, *API_ROUTES]:
            reply = raw_get(port, path, headers)
            status = reply.split(b"\r\n", 1)[0]
            assert status.split()[1] in (b"401", b"403"), (port, path, status)
            body = reply.split(b"\r\n\r\n", 1)[1]
            assert len(body) < 1000 and b"Viser" not in body and b"robot" not in body, (port, path, body[:200])
        for path in ["/", "/api/stream", "/?token=wrong", "/api/stream?token=wrong"]:
            url = f"ws://127.0.0.1:{port}{path}"
            assert websocket_messages(url, headers) == [], (port, path)
            assert websocket_messages(url, headers, subprotocol=None) == [], (port, path)


def test_the_3d_pages_websocket_is_refused_at_its_handshake(guarded):
    """No 101 Switching Protocols: the upgrade gets 401 and Viser never sees the connection."""
    with pytest.raises(InvalidStatus) as refused:
        connect(f"ws://127.0.0.1:{guarded.viser_port}/", subprotocols=[VISER_PROTOCOL], open_timeout=10)
    assert refused.value.response.status_code == 401


# -- with the token: everything, as before ---------------------------------------------------------


def test_the_start_up_line_prints_the_links_with_the_token(guarded):
    deadline = time.monotonic() + 10
    lines = []  # the line may follow warnings the imports printed
    while not (lines := [s for s in guarded.output().splitlines() if s.startswith("Cobot IK Studio:")]):
        assert time.monotonic() < deadline, f"no start-up line in {guarded.output()!r}"
        time.sleep(0.1)
    line = lines[0]
    assert f"{guarded.viewer_url}?token={QUOTED}" in line
    assert f"{guarded.url}/?token={QUOTED}" in line


@pytest.mark.parametrize("which", ["viser", "api"])
def test_the_link_sets_an_http_only_cookie_and_redirects_to_the_page(guarded, which):
    port = guarded.viser_port if which == "viser" else guarded.api_port
    base = f"http://127.0.0.1:{port}"
    link = httpx.get(f"{base}/?token={QUOTED}&initialCameraFov=0.9", follow_redirects=False)
    assert link.status_code == 303 and link.headers["location"] == "/?initialCameraFov=0.9"
    cookie = link.headers["set-cookie"]
    assert cookie.startswith(f"{TOKEN_COOKIE}={QUOTED};")
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie
    assert TOKEN not in link.text and link.content == b""
    with httpx.Client(base_url=base) as browser:
        page = browser.get(f"/?token={QUOTED}", follow_redirects=True)  # as a browser follows it
        assert page.status_code == 200 and str(page.url) == f"{base}/"
        assert (b"Viser client" if which == "viser" else b"Cobot IK Studio") in page.content
        assert browser.get("/index.html" if which == "viser" else "/docs").status_code == 200


def test_a_link_never_redirects_to_another_host(guarded):
    link = httpx.get(f"http://127.0.0.1:{guarded.viser_port}//evil.example/?token={QUOTED}", follow_redirects=False)
    assert link.status_code == 303 and link.headers["location"] == "/evil.example/"


def test_the_3d_pages_websocket_takes_the_cookie_or_the_query(guarded):
    url = f"ws://127.0.0.1:{guarded.viser_port}/"
    with_cookie = websocket_messages(url, {"Cookie": f"{TOKEN_COOKIE}={QUOTED}"})
    assert with_cookie and sum(len(m) for m in with_cookie) > 1000  # the scene: robot meshes and all
    assert websocket_messages(f"{url}?token={QUOTED}", {})
    assert websocket_messages(url, {"Authorization": f"Bearer {TOKEN}"})


def test_the_api_takes_the_bearer_header_or_the_cookie(guarded):
    for headers in ({"Authorization": f"Bearer {TOKEN}"}, {"Cookie": f"{TOKEN_COOKIE}={QUOTED}"}):
        assert "q" in httpx.get(f"{guarded.url}/api/state", headers=headers).json()
    assert httpx.get(f"{guarded.url}/api/state?token={QUOTED}").status_code == 401  # a link is for pages
    stream = f"ws://127.0.0.1:{guarded.api_port}/api/stream"
    assert websocket_messages(stream, {"Cookie": f"{TOKEN_COOKIE}={QUOTED}"}, subprotocol=None)
    assert websocket_messages(f"{stream}?token={QUOTED}", {}, subprotocol=None)


# -- the check itself ----------------------------------------------------------------------------


def test_every_credential_goes_through_one_constant_time_comparison(monkeypatch):
    calls = []
    real = hmac.compare_digest
    monkeypatch.setattr(hmac, "compare_digest", lambda a, b: calls.append((a, b)) or real(a, b))
    check = TokenCheck("secret")
    assert not check.allows({"cookie": f"{TOKEN_COOKIE}=nope"})
    assert not check.allows({}, {"token": "nope2"})
    assert check.page_gate("/", "token=nope3", {}).status == 401
    for value in (b"nope", b"nope2", b"nope3"):
        assert (b"Bearer " + value, b"Bearer secret") in calls
    assert check.allows({"cookie": f"{TOKEN_COOKIE}=secret"}) and check.allows({}, {"token": "secret"})
    assert not TokenCheck("secret").allows({}, None) and TokenCheck(None).allows({})


@pytest.mark.slow
def test_without_a_token_the_3d_page_works_as_before_for_its_own_pages():
    port = free_port()
    server = viser_guard.start_viser("127.0.0.1", port, TokenCheck(None), OriginPolicy())
    try:
        assert httpx.get(f"http://127.0.0.1:{port}/").status_code == 200
        server.scene.add_icosphere("/ball", radius=0.1)
        assert websocket_messages(f"ws://127.0.0.1:{port}/", {})
        assert websocket_messages(f"ws://127.0.0.1:{port}/", {"Origin": f"http://127.0.0.1:{port}"})
        assert websocket_messages(f"ws://127.0.0.1:{port}/", {"Origin": f"http://localhost:{port}"})
    finally:
        server.stop()


def test_a_foreign_page_cannot_open_the_3d_pages_websocket_even_without_a_token():
    """Any site the user visits could otherwise drive the session through the loopback port."""
    port = free_port()
    server = viser_guard.start_viser("127.0.0.1", port, TokenCheck(None), OriginPolicy())
    try:
        server.scene.add_icosphere("/ball", radius=0.1)
        for origin in ("http://evil.example", "null"):
            assert websocket_messages(f"ws://127.0.0.1:{port}/", {"Origin": origin}) == [], origin
            with pytest.raises(InvalidStatus) as refused:
                connect(f"ws://127.0.0.1:{port}/", additional_headers={"Origin": origin}, open_timeout=10)
            assert refused.value.response.status_code == 403
    finally:
        server.stop()


def test_a_viser_that_cannot_be_guarded_is_stopped_and_refused(monkeypatch):
    """If a Viser version stopped starting its server through websockets' serve(), the page would be open."""
    stopped = []

    class Unguardable:
        def __init__(self, **_):
            pass

        def stop(self):
            stopped.append(True)

    monkeypatch.setattr(viser, "ViserServer", Unguardable)
    with pytest.raises(RuntimeError, match="cannot be guarded"):
        viser_guard.start_viser("127.0.0.1", free_port(), TokenCheck("secret"), OriginPolicy())
    assert stopped


# -- without the token: no write, on any route -----------------------------------------------------

AUTHORIZED = {"Authorization": f"Bearer {TOKEN}"}
BALL = {"id": "ball", "shape": "sphere", "center": [0.6, -0.5, 0.3], "radius": 0.05}
WRITES = [  # every write route of the API, each with a body it would take with the token
    ("PATCH", "/api/params", {"q_weight": 3.0}),
    ("POST", "/api/obstacles", {"id": "intruder", "shape": "sphere", "center": [0.5, 0.0, 0.3], "radius": 0.05}),
    ("PUT", "/api/obstacles/ball", {**BALL, "center": [0.7, -0.5, 0.3]}),
    ("DELETE", "/api/obstacles/ball", None),
    ("PUT", "/api/human", {"eye": [1.0, -0.5, 0.5], "gaze": [-1.0, 0.0, 0.0]}),
    ("POST", "/api/control", {"action": "pause", "loop_mode": "once"}),
    ("PUT", "/api/plant", {"kind": "mujoco"}),
    ("POST", "/api/scenario", {"name": "s4-gaze"}),
    ("POST", "/api/run", {"name": "s1-vertical"}),
    ("POST", "/api/tune", {"trials": 1}),
]
WRITE_PATHS = sorted({path for _, path, _ in WRITES})
WEBSOCKETS = ["/api/stream", "/api/tracker"]  # every websocket of the API


def what_writes_change(url: str) -> dict:
    """Everything a write could change, read with the token (the person as given: its estimate moves on)."""
    get = lambda path: httpx.get(f"{url}{path}", headers=AUTHORIZED, timeout=10).json()  # noqa: E731
    state = get("/api/state")
    human = {k: v for k, v in get("/api/human").items() if k != "estimate"}
    kept = {k: state[k] for k in ("scenario", "robot", "running", "mode", "loop_mode", "faults", "plant")}
    return {"params": get("/api/params"), "obstacles": get("/api/obstacles"), "human": human, **kept}


def with_ball(url: str) -> None:
    """The session playing with the obstacle ``ball`` alone, which PUT and DELETE address."""
    for obstacle in httpx.get(f"{url}/api/obstacles", headers=AUTHORIZED, timeout=10).json():
        httpx.delete(f"{url}/api/obstacles/{obstacle['id']}", headers=AUTHORIZED, timeout=10)
    assert httpx.post(f"{url}/api/obstacles", json=BALL, headers=AUTHORIZED, timeout=10).status_code == 201
    assert httpx.post(f"{url}/api/control", json={"action": "play"}, headers=AUTHORIZED, timeout=10).status_code == 200


@pytest.mark.parametrize("headers", WRONG, ids=["none", "bearer+x", "no-scheme", "cookie-wrong", "cookie+x"])
def test_every_write_without_the_token_gets_401_and_changes_nothing(guarded, headers):
    """Every write method on every write route, with the body the route takes where it serves that
    method; one it does not serve gets 401 too (not 405: nothing is told before the token)."""
    with_ball(guarded.url)
    before = what_writes_change(guarded.url)
    assert before["running"] and [o["id"] for o in before["obstacles"]] == ["ball"]
    bodies = {(method, path): body for method, path, body in WRITES}
    for path in WRITE_PATHS:
        for method in sorted(WRITE_METHODS):
            body = bodies.get((method, path), {})
            response = httpx.request(method, f"{guarded.url}{path}", json=body, headers=headers, timeout=30)
            assert response.status_code == 401, (method, path, response.status_code, response.text[:200])
            assert TOKEN not in response.text
    assert what_writes_change(guarded.url) == before


def test_each_write_route_is_one_the_api_serves_with_the_token(guarded):
    """WRITES names real routes: the same requests with the token get past the check (not 401, 404 or 405)."""
    schema = httpx.get(f"{guarded.url}/openapi.json", headers=AUTHORIZED, timeout=10).json()
    served = {(m.upper(), p) for p, ops in schema["paths"].items() for m in ops if m.upper() in WRITE_METHODS}
    named = {(m, "/api/obstacles/{obstacle_id}" if p == "/api/obstacles/ball" else p) for m, p, _ in WRITES}
    assert named == served  # a write route added later is added here too
    with_ball(guarded.url)
    for method, path, body in WRITES[:-2]:  # not a run or a study: they take long and change nothing
        response = httpx.request(method, f"{guarded.url}{path}", json=body, headers=AUTHORIZED, timeout=30)
        assert response.status_code < 300, (method, path, response.status_code, response.text[:200])
    httpx.post(f"{guarded.url}/api/scenario", json={"name": "s1-vertical"}, headers=AUTHORIZED, timeout=30)
    httpx.post(f"{guarded.url}/api/control", json={"action": "play"}, headers=AUTHORIZED, timeout=10)


def websocket_paths(routes: list) -> set[str]:
    """The paths of the websocket routes among ``routes``, those of the routers included among them too."""
    paths = set()
    for route in routes:
        if isinstance(route, WebSocketRoute):
            paths.add(route.path)
        paths |= websocket_paths(getattr(getattr(route, "original_router", None), "routes", []))
    return paths


def test_each_websocket_is_one_the_api_serves():
    """WEBSOCKETS names every websocket route of the API (a websocket added later is added here too)."""
    session = Session(scenario.read("s1-vertical"))
    api = create_api(session, ControlLoop(session))
    assert websocket_paths(api.routes) == set(WEBSOCKETS)
    api.state.context.runs.shutdown()


@pytest.mark.parametrize("headers", WRONG, ids=["none", "bearer+x", "no-scheme", "cookie-wrong", "cookie+x"])
def test_every_websocket_without_the_token_is_refused_at_its_handshake(guarded, headers):
    """No websocket opens without the token (docs/api.md): the handshake gets 403, so no state is
    sent and no body a tracker sends reaches the person; with the token, each works."""
    base = f"ws://127.0.0.1:{guarded.api_port}"
    for path in WEBSOCKETS:
        for query in ("", "?token=wrong"):
            with pytest.raises(InvalidStatus) as refused:
                connect(f"{base}{path}{query}", additional_headers=headers, open_timeout=10)
            assert refused.value.response.status_code == 403, (path, query)
    with connect(f"{base}/api/stream", additional_headers=AUTHORIZED, open_timeout=10) as stream:
        assert "q" in stream.recv(timeout=10)
    with connect(f"{base}/api/tracker", additional_headers=AUTHORIZED, open_timeout=10) as tracker:
        tracker.send('{"eye": [0.0, 0.0], "gaze": [1.0, 0.0, 0.0]}')  # with the token: answered, naming the field
        assert "eye" in tracker.recv(timeout=10)
