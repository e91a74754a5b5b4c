"""Relaxation's return is feasible by design and smooth both ways (docs/method.md §5.1)."""

import copy

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from solver import scenario
from solver.controller import FALLBACK_STATUSES
from solver.runner import run

pytestmark = pytest.mark.slow

S4 = scenario.read("s4-gaze").data


def deviation(result) -> np.ndarray:
    """‖P_e − P_d‖ per period [m], from the result arrays."""
    return np.linalg.norm(np.array(result["ee_position"]) - np.array(result["ref_position"]), axis=1)


def relaxed_scenario(offset, duration, t_rho, q_low, bound, alpha, beta, enabled=True) -> scenario.Scenario:
    data = copy.deepcopy(S4)
    data["trajectory"] = {"duration": duration, "goal": {"offset": offset}}
    data["relaxation"] = {"enabled": enabled, "t_rho": t_rho, "q_low": q_low, "bound": [bound] * 6}
    data["manipulability"] = {"alpha": alpha}
    data["human"]["beta"] = beta
    return scenario.validate(data)


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(
    offset=st.tuples(st.floats(-0.15, 0.15), st.floats(-0.25, 0.25), st.floats(-0.1, 0.2)),
    duration=st.floats(2.5, 6.0),
    t_rho=st.floats(0.5, 2.0),
    q_low=st.floats(-3.0, 2.0).map(lambda e: 10.0**e),
    bound=st.floats(0.5, 20.0),
    alpha=st.sampled_from([0.0, 5000.0, 20000.0]),
    beta=st.sampled_from([0.0, 1000.0]),
)
def test_random_relaxed_runs_never_fall_back_and_end_on_the_goal(offset, duration, t_rho, q_low, bound, alpha, beta):
    args = (list(offset), duration, t_rho, q_low, bound, alpha, beta)
    # Goals well inside the workspace: the same trajectory tracked strictly needs no fallback
    # and keeps m/m_max ≥ 0.3, where the arm can bring its hand back at the return speed.
    strict = run(relaxed_scenario(*args, enabled=False))
    assume(strict["summary"]["fallbacks"] == 0 and min(strict["manipulability_normalized"]) >= 0.3)
    result = run(relaxed_scenario(*args))
    assert [s for s in result["status"] if s in FALLBACK_STATUSES] == []
    assert result["summary"]["final_position_error"] < 1e-3


@pytest.mark.parametrize("name", scenario.shipped())
def test_shipped_scenarios_never_fall_back(name):
    assert run(scenario.read(name))["summary"]["fallbacks"] == 0


def test_the_deviation_rises_over_the_opening_ramp_and_returns_without_ringing():
    result = run(scenario.read("s4-gaze"))
    t, e = np.array(result["t"]), deviation(result)
    t_rho, t_f = S4["relaxation"]["t_rho"], S4["trajectory"]["duration"]
    at = lambda time: e[int(round(time / S4.get("dt", 0.01)))]  # noqa: E731
    # It opens during the ramp, not in its last 10 %: the papers' profile in value space kept
    # the weight above 1e6 until then, and the hand jumped 8 cm in 80 ms just after it.
    assert at(0.9 * t_rho) > 0.5 * at(t_rho) > 0.01
    # It comes back monotonically: from its largest value in the closing ramp on, its rate
    # never changes sign (0.1 µm of numerical noise allowed).
    closing = t >= t_f - t_rho
    back = e[closing][int(np.argmax(e[closing])) :]
    assert np.diff(back).max() < 1e-7
    assert back[0] > 0.05 and back[-1] < 1e-4


def test_the_papers_value_profile_stays_selectable_and_opens_only_at_the_end_of_the_ramp():
    data = copy.deepcopy(S4)
    data["relaxation"]["profile"] = "value"
    e = deviation(run(scenario.validate(data)))
    assert e[90] < 0.2 * e[100]  # the papers' weight is still stiff at 0.9·T_ρ
