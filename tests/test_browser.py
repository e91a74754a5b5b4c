"""The 3D page in headless Chromium: it connects, renders, and its sliders drive the session."""

import os
import shutil
import time

import httpx
import numpy as np
import pytest
from PIL import Image

from tests.app_server import AppProcess

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--headless",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]

if not shutil.which(CHROMIUM):
    if os.environ.get("CI"):
        raise RuntimeError("CI needs Debian's chromium for the browser test (.ci/run installs it)")
    pytest.skip("Debian's chromium is not installed (apt-get install chromium)", allow_module_level=True)

playwright = pytest.importorskip("playwright.sync_api")


@pytest.fixture(scope="module")
def app():
    process = AppProcess("--scenario", "s4-gaze")
    process.wait_ready()
    yield process
    process.stop()


@pytest.fixture(scope="module")
def page(app):
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.set_default_timeout(60_000)
        page.goto(app.viewer_url)
        page.get_by_text("beta (log₁₀)").wait_for()  # the panel is built once the websocket is up
        yield page
        browser.close()


def dark_fraction(path) -> tuple[float, float]:
    """Spread of grey levels and the share of dark (robot) pixels between the two panels."""
    pixels = np.asarray(Image.open(path).convert("L"), float)
    width = pixels.shape[1]
    scene = pixels[:, int(width * 0.25) : int(width * 0.75)]  # between the plots window and the control panel
    return scene.std(), float(np.mean(scene < 120))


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


def test_moving_a_slider_changes_the_parameter_in_the_api(app, page):
    label = page.locator("label", has_text="beta (log₁₀)")
    thumb = page.locator(f"[id='{label.get_attribute('for')}'] [role=slider]")
    before = httpx.get(f"{app.url}/api/params").json()["human"]["beta"]
    thumb.focus()
    for _ in range(10):  # ten steps of 0.1 decade: β × 10
        page.keyboard.press("ArrowRight")
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        beta = httpx.get(f"{app.url}/api/params").json()["human"]["beta"]
        if beta == pytest.approx(before * 10, rel=1e-6):
            break
        time.sleep(0.2)
    assert beta == pytest.approx(before * 10, rel=1e-6)


def test_api_changes_show_in_the_page(app, page):
    httpx.patch(f"{app.url}/api/params", json={"manipulability": {"alpha": 1000.0}})
    label = page.locator("label", has_text="alpha (log₁₀)")
    thumb = page.locator(f"[id='{label.get_attribute('for')}'] [role=slider]")
    page.wait_for_function("el => el.getAttribute('aria-valuenow') === '3'", arg=thumb.element_handle(), timeout=20_000)
