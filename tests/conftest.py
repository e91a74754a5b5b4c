"""Shared fixtures: built-in robots and scenario helpers."""

import copy
import json
import os
import time

import httpx
import pytest
from hypothesis import HealthCheck, settings

from solver import runner, scenario
from solver.robots import load_robot

pytest_plugins = ("tests.app_server",)  # the app and client fixtures of the API tests

# CI (which sets CI=true) runs every property test on the same examples, so that a red run
# is reproducible and a green one is not luck; local runs stay random and find new cases.
# Tests that set max_examples themselves keep their count; the rest run CI_EXAMPLES.
CI_EXAMPLES = 100
settings.register_profile(
    "ci",
    derandomize=True,
    max_examples=CI_EXAMPLES,
    deadline=None,
    database=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],  # a shared CI machine is slow at times, as Hypothesis's own "ci"
)
if os.environ.get("CI"):
    settings.load_profile("ci")

Q_HOME = [0.3, -0.4, -0.8, 1.2, 0.5, 1.0, 0.0]


@pytest.fixture(params=["baxter_right", "baxter_left", "panda"])
def robot(request):
    return load_robot(request.param)


def shipped(name: str) -> dict:
    return json.loads((scenario.SCENARIOS / f"{name}.json").read_text())


def run(data: dict, **sections) -> dict:
    """Runs ``data`` with top-level keys or sections replaced."""
    data = copy.deepcopy(data)
    for key, value in sections.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    return runner.run(scenario.validate(data))


def loop_rates(urls: list[str], seconds: float) -> list[float]:
    """The live loops' rates over the same next ``seconds`` [Hz]: each its own period count over its
    own clock (``GET /api/health``). Compare a loop with a twin measured in the same window: the
    machine's other load, which an absolute threshold would measure too, then cancels."""
    first = [httpx.get(f"{url}/api/health", timeout=10).json() for url in urls]
    time.sleep(seconds)
    last = [httpx.get(f"{url}/api/health", timeout=10).json() for url in urls]
    return [(b["periods"] - a["periods"]) / (b["uptime_s"] - a["uptime_s"]) for a, b in zip(first, last)]


def wait_for(condition, timeout: float = 10.0) -> bool:
    """Polls ``condition`` until it holds (True) or ``timeout`` [s] passes (False): a period may
    be late on a busy machine, so no test reads the state after a fixed sleep."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True
