"""The magnitudes the app accepts for positions, speeds and directions, from any source.

``solver.scenario.validate`` takes any finite number, which is right for files but not for a
live loop: a goal 1e300 m away is finite, and ProxQP then spends about a second on each
solve of its period. The API's bodies (:mod:`app.schemas`) and every scenario the live
session loads or the API runs offline (:func:`check_scene`) are held to these bounds.
"""

from __future__ import annotations

from typing import Any

from solver.errors import ScenarioError

WORKSPACE = 100.0  # [m] bound on every coordinate, far beyond any arm's reach
MAX_SPEED = 10.0  # [m/s] bound on an obstacle's own velocity
MAX_DIRECTION = 1e3  # bound on a gaze direction's components (its length does not matter)


def _within(value: Any, bound: float, field: str, unit: str) -> None:
    if isinstance(value, list) and any(abs(x) > bound for x in value):
        raise ScenarioError(field, f"expected components within ±{bound:g}{unit}, got {value}")


def check_scene(data: dict[str, Any]) -> None:
    """Checks a validated scenario's goals, obstacles and human against the bounds above.

    Raises:
        ScenarioError: naming the first value out of bounds (``trajectory.goal.offset``, …).
    """
    trajectory = data["trajectory"]
    goals = [("trajectory.goal", trajectory["goal"])] if "goal" in trajectory else []
    goals += [(f"trajectory.waypoints[{i}].goal", w["goal"]) for i, w in enumerate(trajectory.get("waypoints", []))]
    for field, goal in goals:
        for key in ("offset", "position"):
            _within(goal.get(key), WORKSPACE, f"{field}.{key}", " m")
    for i, obstacle in enumerate(data["obstacles"]):
        for key in ("center", "a", "b"):
            _within(obstacle.get(key), WORKSPACE, f"obstacles[{i}].{key}", " m")
        _within(obstacle.get("velocity"), MAX_SPEED, f"obstacles[{i}].velocity", " m/s")
    _within(data["human"].get("eye"), WORKSPACE, "human.eye", " m")
    _within(data["human"].get("gaze"), MAX_DIRECTION, "human.gaze", "")
