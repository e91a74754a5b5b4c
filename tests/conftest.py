"""Shared fixtures: built-in robots and scenario helpers."""

import copy
import json

import pytest

from solver import runner, scenario
from solver.robots import load_robot

pytest_plugins = ("tests.app_server",)  # the app and client fixtures of the API tests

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
