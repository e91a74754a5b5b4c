"""Under CI (``CI=true``, which ``.ci/run`` exports) a missing browser fails the browser test; elsewhere it skips."""

import os
import subprocess
import sys

import pytest

from tests.app_server import ROOT


def run_browser_test(ci: str | None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env["COBOT_CHROMIUM"] = str(ROOT / "no-such-chromium")
    if ci is not None:
        env["CI"] = ci
    return subprocess.run(
        [sys.executable, "-m", "pytest", "tests/test_browser.py", "-rs", "-p", "no:cacheprovider"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.slow
def test_a_missing_chromium_fails_under_ci_and_skips_elsewhere():
    failed = run_browser_test("true")
    assert failed.returncode == 1, failed.stdout  # every browser test errors in its fixture: a red run
    assert "CI needs the browser test" in failed.stdout and "skipped" not in failed.stdout
    skipped = run_browser_test(None)
    assert skipped.returncode in (0, 5), skipped.stdout  # 5: the module skipped, no test collected
    assert "SKIPPED" in skipped.stdout and "chromium is not installed" in skipped.stdout, skipped.stdout


def test_ci_run_exports_ci_true():
    assert "export CI=true" in (ROOT / ".ci" / "run").read_text()
