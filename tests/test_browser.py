"""The 3D page in headless Chromium, opened with the token: it renders (the person as a body), its
sliders, checkboxes and gizmos drive the session.

Without Debian's chromium (or Playwright) the module is skipped on a developer's machine and
fails under CI (``CI=true``, which ``.ci/run`` exports too), so that CI never passes without it.
"""

import os
import shutil
import time

import httpx
import numpy as np
import pytest
from PIL import Image

from app.person_pose import standing_body
from tests.app_server import AppProcess

pytestmark = pytest.mark.slow

CHROMIUM = os.environ.get("COBOT_CHROMIUM", "/usr/bin/chromium")
ARGS = [
    "--headless",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
IN_CI = os.environ.get("CI", "").lower() in {"1", "true", "yes"}
TOKEN = "browser-token"
BEARER = {"Authorization": f"Bearer {TOKEN}"}
BALL = {"id": "ball", "shape": "sphere", "center": [0.9, -0.3, 0.9], "radius": 0.06}
EYE, GAZE = [1.3, -1.1, 0.6], [-1.0, 0.6, -0.4]  # s4-gaze's person, a step back
HUMAN = {"eye": EYE, "gaze": GAZE, "body": standing_body({"eye": EYE, "gaze": GAZE})}

try:
    from playwright.sync_api import sync_playwright
except ImportError:
    sync_playwright = None

MISSING = (
    f"Debian's chromium is not installed at {CHROMIUM} (apt-get install chromium)"
    if not shutil.which(CHROMIUM)
    else "Playwright is not installed (pip install -e '.[dev]')"
    if sync_playwright is None
    else None
)
if MISSING and not IN_CI:
    pytest.skip(MISSING, allow_module_level=True)


@pytest.fixture(scope="module")
def app():
    if MISSING:  # CI=true: a missing browser is a failure, never a skip
        pytest.fail(f"CI needs the browser test: {MISSING}; .ci/run installs it", pytrace=False)
    process = AppProcess("--scenario", "s4-gaze", "--token", TOKEN)
    process.wait_ready(headers=BEARER)
    assert httpx.post(f"{process.url}/api/obstacles", json=BALL, headers=BEARER).status_code == 201
    assert httpx.put(f"{process.url}/api/human", json=HUMAN, headers=BEARER).status_code == 200
    yield process
    process.stop()


@pytest.fixture(scope="module")
def page(app):
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.set_default_timeout(60_000)
        page.goto(f"{app.viewer_url}?token={TOKEN}")  # the link the app prints at start-up
        page.get_by_text("beta (log₁₀)").wait_for()  # the panel is built once the websocket is up
        yield page
        browser.close()


def api(app, method: str, path: str, **kwargs) -> httpx.Response:
    return httpx.request(method, f"{app.url}{path}", headers=BEARER, timeout=10, **kwargs)


def until(condition, timeout: float = 150.0):
    """Polls ``condition`` until it returns something truthy; returns its last value. The bound is
    generous: in software WebGL one screenshot of the scene takes 15–30 s on a 2-core machine."""
    deadline = time.monotonic() + timeout
    while not (value := condition()) and time.monotonic() < deadline:
        time.sleep(0.2)
    return value


def dark_fraction(path) -> tuple[float, float]:
    """Spread of grey levels and the share of dark (robot) pixels between the two panels."""
    pixels = np.asarray(Image.open(path).convert("L"), float)
    width = pixels.shape[1]
    scene = pixels[:, int(width * 0.25) : int(width * 0.75)]  # between the plots window and the control panel
    return scene.std(), float(np.mean(scene < 120))


def test_the_link_sets_an_http_only_cookie_and_leaves_the_address(app, page):
    assert "token" not in page.url
    (cookie,) = [c for c in page.context.cookies() if c["name"] == "cobot_token"]
    assert cookie["httpOnly"] and cookie["sameSite"] == "Strict"
    assert page.evaluate("document.cookie") == ""  # the page's scripts cannot read it


def test_page_connects_and_renders_the_scene(page, tmp_path):
    shot = tmp_path / "app.png"
    for _ in range(8):  # meshes (~6 MB) load and fade in under software WebGL: poll
        page.wait_for_timeout(4000)
        page.screenshot(path=str(shot))
        spread, dark = dark_fraction(shot)
        if dark > 0.01:
            break
    if os.environ.get("COBOT_SCREENSHOT"):  # how the README's screenshot is made
        shutil.copy(shot, os.environ["COBOT_SCREENSHOT"])
    assert spread > 15, "the canvas looks blank"
    assert dark > 0.01, "no dark robot pixels in the scene"
    assert page.get_by_text("Connected").count() >= 1


# Where world points land on the page, from the page's own camera (see GIZMO_AXIS below).
PROJECT = """(points) => {
  const m = window.__viserMutable, world = m.nodeRefFromName[""], box = m.canvas.getBoundingClientRect();
  const V = world.position.constructor;
  world.updateWorldMatrix(true, false);
  return points.map(([x, y, z]) => {
    const p = world.localToWorld(new V(x, y, z)).project(m.camera);
    return [box.left + ((p.x + 1) / 2) * box.width, box.top + ((1 - p.y) / 2) * box.height];
  });
}"""


def torso_pixels(page, path) -> np.ndarray:
    """A screenshot's median colour around the middle of the person's torso, on the page."""
    body = HUMAN["body"]
    chest = 0.4 * np.array(body["pelvis"]) + 0.6 * np.array(body["neck"])
    ((x, y),) = page.evaluate(PROJECT, [chest.tolist()])
    page.screenshot(path=str(path))
    pixels = np.asarray(Image.open(path).convert("RGB"), float)
    return np.median(pixels[int(y) - 4 : int(y) + 5, int(x) - 4 : int(x) + 5].reshape(-1, 3), axis=0)


def shirt(rgb: np.ndarray) -> bool:
    """The torso's blue, however lit: nothing else in the scene is blue there (the floor is grey)."""
    red, _, blue = rgb
    return blue > red + 30


def checkbox(page, label: str):
    """The label of the side panel's checkbox ``label``: clicking it toggles the box."""
    return page.locator("label", has_text=label).first


def test_the_person_is_drawn_as_a_body_and_its_switch_takes_it_away(app, page, tmp_path):
    def drawn() -> bool:
        return shirt(torso_pixels(page, tmp_path / "person.png"))

    if os.environ.get("COBOT_PERSON_SCREENSHOT"):  # to look at it
        page.screenshot(path=os.environ["COBOT_PERSON_SCREENSHOT"])
    assert until(drawn), f"no blue torso on the page: {torso_pixels(page, tmp_path / 'person.png')}"
    checkbox(page, "body").click()
    assert until(lambda: "body" not in api(app, "GET", "/api/human").json()), "the switch did not reach the session"
    assert until(lambda: not drawn()), "the torso is still drawn without a body"
    checkbox(page, "body").click()  # a standing body around the eyes: the one the test started with
    body = until(lambda: api(app, "GET", "/api/human").json().get("body"))
    assert body.keys() == HUMAN["body"].keys()
    for name, position in HUMAN["body"].items():
        np.testing.assert_allclose(body[name], position, atol=1e-9)
    assert until(drawn)


def test_the_person_folders_ssm_switch_drives_the_session(app, page):
    def enabled() -> bool:
        return api(app, "GET", "/api/params").json()["ssm"]["enabled"]

    assert not enabled()
    checkbox(page, "speed and separation monitoring").click()
    assert until(enabled), "the SSM switch did not reach the session"
    metrics = until(lambda: (m := api(app, "GET", "/api/state").json()["metrics"])["separation"] is not None and m)
    assert metrics["protective_distance"] >= 0.05  # monitored: S and S_p are reported
    checkbox(page, "speed and separation monitoring").click()
    assert until(lambda: not enabled())


def test_moving_a_slider_changes_the_parameter_in_the_api(app, page):
    label = page.locator("label", has_text="beta (log₁₀)")
    thumb = page.locator(f"[id='{label.get_attribute('for')}'] [role=slider]")
    before = api(app, "GET", "/api/params").json()["human"]["beta"]
    thumb.focus()
    for _ in range(10):  # ten steps of 0.1 decade: β × 10
        page.keyboard.press("ArrowRight")

    def beta() -> float:
        return api(app, "GET", "/api/params").json()["human"]["beta"]

    until(lambda: beta() == pytest.approx(before * 10, rel=1e-6))
    assert beta() == pytest.approx(before * 10, rel=1e-6)


def test_api_changes_show_in_the_page(app, page):
    api(app, "PATCH", "/api/params", json={"manipulability": {"alpha": 1000.0}})
    label = page.locator("label", has_text="alpha (log₁₀)")
    thumb = page.locator(f"[id='{label.get_attribute('for')}'] [role=slider]")
    page.wait_for_function("el => el.getAttribute('aria-valuenow') === '3'", arg=thumb.element_handle(), timeout=20_000)


# -- dragging gizmos with the mouse ---------------------------------------------------------

# Where points of a gizmo's axis land on the screen, from the page's own camera and scene
# graph (Viser exposes them for tests as window.__viserMutable): points at distances ``ts``
# [m] along the gizmo's local axis ``axis``, in page pixels, and that axis in world coordinates.
GIZMO_AXIS = """([name, axis, ts]) => {
  const m = window.__viserMutable, gizmo = m.nodeRefFromName[name], world = m.nodeRefFromName[""];
  const V = gizmo.position.constructor, box = m.canvas.getBoundingClientRect();
  gizmo.updateWorldMatrix(true, false);
  const along = (t) => { const v = new V(0, 0, 0); v.setComponent(axis, t); return gizmo.localToWorld(v); };
  const screen = ts.map((t) => {
    const p = along(t).project(m.camera);
    return [box.left + ((p.x + 1) / 2) * box.width, box.top + ((1 - p.y) / 2) * box.height];
  });
  const origin = world.worldToLocal(along(0)), tip = world.worldToLocal(along(1));
  return {
    scale: window.__viserSceneTree.getState()[name].message.props.scale,
    screen,
    direction: tip.sub(origin).toArray(),
  };
}"""
DRAG_PIXELS = 70.0


def drag_gizmo(page, name: str, axes: tuple[int, ...] = (0, 1, 2)) -> np.ndarray:
    """Drags the arrow of ``name``'s gizmo (of its ``axes``) that looks longest on screen, with the mouse.

    Returns:
        The displacement [m, world] that drag should give: the point of the arrow's line
        under the mouse where it was released, minus the one where it was pressed.
    """
    scale = page.evaluate(GIZMO_AXIS, [name, 0, [0.0]])["scale"]
    grab = 0.8 * scale  # on the arrow's head: clear of the rotation rings and plane handles
    shown = {axis: page.evaluate(GIZMO_AXIS, [name, axis, [0.0, grab]]) for axis in axes}
    lengths = {axis: np.subtract(*a["screen"][::-1]) for axis, a in shown.items()}
    axis = max(lengths, key=lambda a: np.linalg.norm(lengths[a]))
    start = np.array(shown[axis]["screen"][1])
    end = start + DRAG_PIXELS * lengths[axis] / np.linalg.norm(lengths[axis])
    for x, y in (start, end):  # both on the canvas, not under a panel or a notification
        assert page.evaluate("([x, y]) => document.elementFromPoint(x, y) === window.__viserMutable.canvas", [x, y]), (
            f"{name}'s gizmo is hidden at {x:.0f}, {y:.0f}"
        )
    # Where on the axis the released mouse points: the t whose projection is nearest.
    ts = np.linspace(grab, grab + 1.0, 2001)
    projected = np.array(page.evaluate(GIZMO_AXIS, [name, axis, ts.tolist()])["screen"])
    t_end = ts[np.argmin(np.linalg.norm(projected - end, axis=1))]
    page.mouse.move(*start)
    page.mouse.down()
    page.mouse.move(*end, steps=14)
    page.mouse.up()
    return (t_end - grab) * np.array(shown[axis]["direction"])


def test_dragging_the_persons_gizmo_moves_the_whole_person_in_the_api(app, page):
    before = api(app, "GET", "/api/human").json()
    shift = drag_gizmo(page, "/person", axes=(0, 1))  # it slides on the floor: no vertical arrow
    assert np.linalg.norm(shift) > 0.05 and abs(shift[2]) < 1e-6  # the drag is worth measuring
    moved = until(lambda: api(app, "GET", "/api/human").json()["eye"] != before["eye"])
    assert moved, "the drag did not reach the session"
    time.sleep(0.5)  # the drag's last update
    after = api(app, "GET", "/api/human").json()
    np.testing.assert_allclose(after["eye"], np.add(before["eye"], shift), atol=0.01)
    for name, position in before["body"].items():  # the whole body, with the eyes
        np.testing.assert_allclose(after["body"][name], np.add(position, shift), atol=0.01)
    np.testing.assert_allclose(after["gaze"], before["gaze"], atol=1e-6)  # a translation: the gaze is kept


def test_dragging_an_obstacles_gizmo_moves_it_in_the_api(app, page):
    def ball() -> dict:
        return {o["id"]: o for o in api(app, "GET", "/api/obstacles").json()}["ball"]

    before = ball()
    (name,) = page.evaluate(
        "() => Object.keys(window.__viserMutable.nodeRefFromName).filter((n) => /^\\/obstacles\\/\\d+$/.test(n))"
    )
    expected = np.array(before["center"]) + drag_gizmo(page, name)
    assert np.linalg.norm(expected - before["center"]) > 0.05
    assert until(lambda: ball()["center"] != before["center"]), "the drag did not reach the session"
    time.sleep(0.5)
    after = ball()
    np.testing.assert_allclose(after["center"], expected, atol=0.01)
    assert after["radius"] == before["radius"]
