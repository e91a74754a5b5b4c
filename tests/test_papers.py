"""The papers' qualitative results as comparisons between runs (docs/method.md §14)."""

from dataclasses import replace

import numpy as np
import pytest

from solver import scenario
from solver.controller import Controller
from tests.conftest import run, shipped

pytestmark = pytest.mark.slow


def mean_m(result):
    return result["summary"]["mean_manipulability_normalized"]


def test_alpha_raises_manipulability_while_tracking_exactly():
    base = shipped("s1-vertical")
    without, with_alpha = run(base, manipulability={"alpha": 0.0}), run(base)
    assert mean_m(with_alpha) >= mean_m(without) + 0.02
    assert with_alpha["summary"]["max_position_error"] < 1e-3


def test_relaxation_raises_manipulability_further_and_ends_on_goal():
    base = shipped("s1-vertical")
    strict, relaxed = run(base), run(base, relaxation={"enabled": True})
    assert mean_m(relaxed) > mean_m(strict) + 0.005
    assert relaxed["summary"]["final_position_error"] < 1e-3


def test_second_order_brings_no_gain_over_first_order():
    base = shipped("s1-vertical")
    first, second = run(base), run(base, manipulability={"order": 2})
    assert abs(mean_m(second) - mean_m(first)) < 0.01


def test_symmetric_start_shows_no_gain_from_alpha():
    """docs/method.md §14, the caution: at the neutral pose ∇m has no self-motion component."""
    # A move down keeps the arm symmetric and clear of the stretched-elbow singularity that
    # s1's move up reaches from this pose.
    base = dict(shipped("s1-vertical"), q0=[0.0, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0])
    base["trajectory"] = {"duration": 3.0, "goal": {"offset": [0.0, 0.0, -0.1]}}
    without, with_alpha = run(base, manipulability={"alpha": 0.0}), run(base)
    assert abs(mean_m(with_alpha) - mean_m(without)) < 0.005
    assert without["summary"]["fallbacks"] == with_alpha["summary"]["fallbacks"] == 0


def test_near_singularity_relaxation_lifts_the_index_and_reaches_the_goal():
    base = shipped("s2-singularity")
    strict, relaxed = run(base, relaxation={"enabled": False}), run(base)
    assert mean_m(relaxed) >= mean_m(strict) + 0.1
    assert relaxed["summary"]["final_position_error"] < 1e-3


def test_relaxation_with_nothing_to_gain_stays_on_the_path():
    base = shipped("s1-vertical")
    result = run(base, manipulability={"alpha": 0.0}, relaxation={"enabled": True, "q_low": 100.0})
    assert result["summary"]["max_position_error"] < 2e-3


@pytest.mark.parametrize("approach", ["quadratic", "linear"])
def test_gaze_term_lowers_gaze_distance_with_relaxation(approach):
    base = shipped("s4-gaze")
    without = run(base, human={"beta": 0.0})
    with_beta = run(base, human={"approach": approach})
    assert with_beta["summary"]["mean_gaze_distance"] <= 0.85 * without["summary"]["mean_gaze_distance"]
    assert with_beta["summary"]["final_position_error"] < 1e-3


def test_gaze_term_cannot_move_a_strictly_tracked_hand():
    """Under strict tracking d_h depends on P_e alone, which the task fixes (docs/method.md §7)."""
    base = shipped("s4-gaze")
    without = run(base, human={"beta": 0.0}, relaxation={"enabled": False})
    with_beta = run(base, relaxation={"enabled": False})
    assert with_beta["summary"]["mean_gaze_distance"] == pytest.approx(
        without["summary"]["mean_gaze_distance"], abs=1e-4
    )


def test_obstacle_constraint_keeps_the_security_distance():
    base = shipped("s3-obstacle-elbow")
    d_s = scenario.validate(base).data["collision"]["d_s"]
    off, on = run(base, collision={"enabled": False}), run(base)
    assert min(off["min_obstacle_distance"]) < d_s - 0.01
    assert min(on["min_obstacle_distance"]) >= d_s - 1e-4  # measured: d_s + 3e-8 m
    assert on["summary"]["max_position_error"] < 1e-3  # the redundancy did it, not the path


def test_moving_obstacle_is_avoided(monkeypatch):
    """An obstacle that moves toward the arm pushes it away (the v_2 term of docs/method.md §4): the same
    run with the ball's velocity hidden from the damper (it still moves) loses the security distance."""
    base = shipped("s3-obstacle-elbow")
    d_s = scenario.validate(base).data["collision"]["d_s"]
    ball = dict(base["obstacles"][0], center=[0.6, -0.3, 0.62], velocity=[-0.03, -0.03, 0.0])
    moving = {"obstacles": [ball], "relaxation": {"enabled": True, "q_low": 100.0}}
    result = run(base, **moving)
    assert min(result["min_obstacle_distance"]) >= d_s - 1e-4  # measured: d_s + 2.6e-6 m
    step = Controller.step

    def told_it_stands_still(self, q, period):  # the runner still moves the ball and measures the distance to it
        still = [replace(o, velocity=np.zeros(3)) for o in period.obstacles]
        return step(self, q, replace(period, obstacles=still))

    monkeypatch.setattr(Controller, "step", told_it_stands_still)
    monkeypatch.setenv("COBOT_BACKEND", "python")  # periods through Controller.step, not a compiled run
    blind = run(base, **moving)
    monkeypatch.undo()
    assert min(blind["min_obstacle_distance"]) < d_s - 2e-3  # measured: d_s − 4.1 mm
    frozen = run(base, obstacles=[ball], collision={"enabled": False})
    assert min(frozen["min_obstacle_distance"]) < 0.04
    assert np.isfinite(np.array(result["qd"])).all()
