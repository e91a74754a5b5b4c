"""The package as a user installs it: the wheel, in a clean venv, run from a folder outside the repository.

The wheel is built with this venv's build requirements and the CMake build folder ``build/``, so
only a first build compiles the core (about 4 min on 2 cores). The clean venv gets the wheel
alone; its dependencies are this venv's, made visible by a ``.pth`` file, which appends them after
the clean venv's own site-packages: ``solver`` and ``app`` come from the wheel.
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import httpx
import pytest

from solver.files import asset
from tests.app_server import ROOT, free_port
from tests.conftest import wait_for

pytestmark = pytest.mark.slow


def run(command: list, cwd: Path, timeout: float = 120) -> str:
    """The standard output of ``command``, which must succeed."""
    done = subprocess.run([str(c) for c in command], cwd=cwd, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, f"{command} exited {done.returncode}:\n{done.stdout}\n{done.stderr}"
    return done.stdout


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[Path, Path]:
    """The clean venv's interpreter, with the wheel installed, and a folder outside the repository."""
    folder = tmp_path_factory.mktemp("wheel")
    pip = [sys.executable, "-m", "pip"]
    build = [*pip, "wheel", "--no-build-isolation", "--no-deps", "-Cbuild-dir=build", "--wheel-dir", folder, "."]
    run(build, ROOT, timeout=1800)
    (wheel,) = folder.glob("*.whl")
    venv.create(folder / "venv", symlinks=True)
    python = folder / "venv" / "bin" / "python"
    run([*pip, "--python", python, "install", "--quiet", "--no-deps", "--no-index", wheel], folder)
    site_packages = Path(run([python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], folder).strip())
    dependencies = Path(sysconfig.get_path("purelib"))
    # This venv's site-packages, and cmeel's line of its .pth, which adds the Pinocchio wheels' prefix.
    (site_packages / "dependencies.pth").write_text(f"{dependencies}\nimport cmeel_pth\n")
    # The core finds Pinocchio's libraries at $ORIGIN/../cmeel.prefix/lib and MuJoCo's at
    # $ORIGIN/../mujoco, as in a venv that installed pin and mujoco itself.
    (site_packages / "cmeel.prefix").symlink_to(dependencies / "cmeel.prefix")
    (site_packages / "mujoco").symlink_to(dependencies / "mujoco")
    return python, tmp_path_factory.mktemp("elsewhere")


def test_the_wheel_carries_the_package_and_its_core(installed):
    python, cwd = installed
    modules = ["app.__main__", "solver", "solver._core"]
    code = f"import importlib.util, solver._core; print(*(importlib.util.find_spec(m).origin for m in {modules}))"
    files = run([python, "-c", code], cwd).split()
    assert len(files) == len(modules)
    for file in files:
        assert Path(file).is_relative_to(python.parent.parent), file


def test_a_shipped_scenario_runs(installed):
    python, cwd = installed
    run([python, "-m", "solver", "run", "s1-vertical", "--out", "result.json"], cwd)
    result = json.loads((cwd / "result.json").read_text())
    assert result["scenario"] == "s1-vertical"
    assert result["m_max"] == json.loads(asset("m_max.json").read_text())["baxter_right"]  # the cached value
    assert result["summary"]["final_position_error"] < 1e-3


def answers(url: str) -> bool:
    with contextlib.suppress(httpx.HTTPError):
        return httpx.get(url, timeout=2).status_code == 200
    return False


def test_the_app_starts_headless(installed):
    python, cwd = installed
    api_port, viser_port = free_port(), free_port()
    url = f"http://127.0.0.1:{api_port}"
    command = [python, "-m", "app", "--headless", "--api-port", api_port, "--viser-port", viser_port]
    with (cwd / "app.log").open("w") as log:
        process = subprocess.Popen([str(c) for c in command], cwd=cwd, stdout=log, stderr=subprocess.STDOUT)
    try:
        wait_for(lambda: process.poll() is not None or answers(f"{url}/api/health"), timeout=180)
        assert answers(f"{url}/api/health"), (cwd / "app.log").read_text()
        assert answers(f"{url}/") and answers(f"{url}/static/style.css")  # the landing page and its web assets
    finally:
        process.kill()
        process.wait()
