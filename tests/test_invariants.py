"""Whole-run invariants on the shipped scenarios and on random ones (docs/method.md §3, §4, §5, §12)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from solver import runner, scenario
from solver.robots import load_robot
from tests.conftest import Q_HOME

pytestmark = pytest.mark.slow

# the statuses that are not fallbacks
NORMAL_STATUSES = ("ok", "singularity_slowdown", "singularity_stop", "ssm_slowdown", "protective_stop")


def check_invariants(data: dict, result: dict, max_fallbacks: int = 0, below_d_s: float = 1e-4) -> None:
    """Every whole-run invariant, on every run: limits, integration, the security distance, the
    fallback count, and the tracking that the run's fallbacks leave checkable.

    Args:
        max_fallbacks: fallback periods the run may have. 0 unless the caller names a reason
            (and, where that reason is a bug being fixed, the count measured today).
        below_d_s: how far below d_s the linearised damper may let a body go [m] (shipped
            scenarios: measured d_s + 3e-8 m, never below).
    """
    robot = load_robot(data.get("robot", "baxter_right"))
    loaded = scenario.validate(data).data
    q, qd = np.array(result["q"]), np.array(result["qd"])
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(qd))
    assert np.all(q >= robot.q_min) and np.all(q <= robot.q_max), "joint limit crossed"
    assert np.all(np.abs(qd) <= robot.v_max), "velocity limit exceeded"
    np.testing.assert_allclose(q[1:], q[:-1] + loaded["dt"] * qd[:-1], rtol=0, atol=1e-12)
    assert np.all(qd[-1] == 0)
    summary = result["summary"]
    if loaded["collision"]["enabled"] and loaded["obstacles"]:
        distances = np.array(result["min_obstacle_distance"])
        if distances[0] >= loaded["collision"]["d_s"]:
            assert distances.min() >= loaded["collision"]["d_s"] - below_d_s, "security distance not kept"
    fell_back = [k for k, status in enumerate(result["status"][:-1]) if status not in NORMAL_STATUSES]
    assert summary["fallbacks"] == len(fell_back), "the summary's fallback count is not the run's"
    assert len(fell_back) <= max_fallbacks, f"{len(fell_back)} fallback periods (allowed: {max_fallbacks})"
    errors = np.linalg.norm(np.array(result["ee_position"]) - np.array(result["ref_position"]), axis=1)
    if not loaded["relaxation"]["enabled"]:
        # A strict period tracks exactly or falls back: up to the first fallback the hand is on the path
        # (obstacles or not: the arm's redundancy, not the path, gives way to them).
        tracked = errors[: fell_back[0] + 1] if fell_back else errors
        assert tracked.max() <= 1e-3, "strict tracking left the path"
    elif not fell_back and goal_reachable(data) and summary["final_position_error"] > 1e-3:
        # Relaxed, the stiff end window brings the hand back unless the QP could not (a fallback) or
        # an obstacle holds the arm at the end (safety first: the slack takes the difference).
        held = loaded["collision"]["enabled"] and loaded["obstacles"]
        held = held and result["min_obstacle_distance"][-1] < loaded["collision"]["d_i"]
        assert held, "relaxed run did not end on the goal, with nothing in the way"


def goal_reachable(data: dict) -> bool:
    """Whether strict tracking, with nothing else asked, follows the path to the goal."""
    strict = {k: v for k, v in data.items() if k not in ("relaxation", "manipulability", "human", "obstacles")}
    summary = runner.run(scenario.validate(strict))["summary"]
    return summary["fallbacks"] == 0 and summary["final_position_error"] <= 1e-3


@pytest.mark.parametrize("name", scenario.shipped())
def test_shipped_scenarios_keep_every_invariant(name):
    data = scenario.read(name).data
    result = runner.run(scenario.validate(data))
    check_invariants(data, result)  # no fallback period (s2 had 52 before relaxation's designed return)


@pytest.mark.parametrize("name", ["s1-vertical", "s3-obstacle-elbow"])
def test_strict_scenarios_track_without_fallback(name):
    result = runner.run(scenario.read(name))
    assert result["summary"]["fallbacks"] == 0
    assert result["summary"]["max_position_error"] <= 1e-3


vectors = st.lists(st.floats(-0.15, 0.15), min_size=3, max_size=3)


@st.composite
def random_scenarios(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    robot = load_robot("baxter_right")
    q0 = (np.array(Q_HOME) + rng.uniform(-0.3, 0.3, 7)).clip(robot.q_min + 0.05, robot.q_max - 0.05)
    p_ee = robot.ee_pose(q0).translation
    data = {
        "name": "random",
        "q0": q0.tolist(),
        "trajectory": {"duration": draw(st.floats(1.2, 2.0)), "goal": {"offset": draw(vectors)}},
        "manipulability": {
            "alpha": draw(st.sampled_from([0.0, 1000.0, 20000.0])),
            "approach": draw(st.sampled_from(["linear", "quadratic"])),
        },
        # T_ρ long enough for the arm to come back from T·δ⁺ at its speed limits (docs/method.md §5.1)
        "relaxation": {"enabled": draw(st.booleans()), "t_rho": 0.6, "q_low": draw(st.sampled_from([0.1, 10.0]))},
        "human": {
            "eye": (p_ee + rng.uniform(-1, 1, 3)).tolist(),
            "gaze": rng.normal(size=3).tolist(),
            "beta": draw(st.sampled_from([0.0, 100.0, 1000.0])),
            "approach": draw(st.sampled_from(["linear", "quadratic"])),
        },
        "obstacles": [
            {"id": f"o{i}", "shape": "sphere", "center": (p_ee + rng.uniform(-0.25, 0.25, 3)).tolist(), "radius": 0.05}
            for i in range(draw(st.integers(0, 3)))
        ],
    }
    return data


def allowed_fallbacks(data: dict, result: dict) -> int:
    """The fallback periods a random scenario may have, and why."""
    loaded = scenario.validate(data).data
    periods = len(result["status"]) - 1
    # the person is an obstacle too (docs/method.md §9): their head sphere, here
    distances = [d for d in result["min_obstacle_distance"] + result["human_separation"] if d is not None]
    if distances and min(distances) < loaded["collision"]["d_i"]:
        return periods  # safety first: an obstacle in the way may make the task infeasible, any number of times
    if not goal_reachable(data):
        return periods  # the path itself is beyond the arm (limits, speed): the ladder is the behaviour
    # A path the arm can follow with nothing in the way: never, strict or relaxed (relaxed runs fell back
    # in up to 39 % of their periods before relaxation's designed return; 0 in 197 examples since)
    return 0


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_scenarios())
def test_random_scenarios_keep_every_invariant(data):
    result = runner.run(scenario.validate(data))
    # below_d_s: fast passes by a sphere lose up to 0.68 mm to the damper's one-period linearisation
    # (measured: 3 of 1,100 examples at c9a3b3a, in relaxed fallback periods)
    check_invariants(data, result, max_fallbacks=allowed_fallbacks(data, result), below_d_s=1.5e-3)
