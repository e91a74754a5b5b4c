"""The QP solver (docs/method.md §2) in the Python reference and the core: rows nearly parallel to
a tighter one are left out and put back when the solution violates them; the problem is scaled
again as the cost weights sweep."""

import numpy as np
import pytest

from solver import compiled, runner, scenario
from solver.qp import INFINITY, SCREEN_COSINE, QpProblem, QpSolver, screened_rows
from solver.tune.search import apply_settings

# ProxQP stops on its primal and dual residuals (1e-9) and leaves an active row's complementarity
# looser: on these QPs its minimiser lies up to 5e-5 inside the binding plane.
ACCURACY = 1e-4
SOLVERS = ["python", pytest.param("compiled", marks=pytest.mark.skipif(not compiled.available(), reason="no core"))]


def solve(backend: str, H, g, C, u) -> np.ndarray | None:
    """``backend``'s solver on min ½ xᵀHx + gᵀx s.t. C x ≤ u, from a cold start."""
    n = len(g)
    problem = QpProblem(
        H=H, g=g, A=np.zeros((0, n)), b=np.zeros(0), C=C, u=u, lower=np.full(n, -INFINITY), upper=np.full(n, INFINITY)
    )
    if backend == "python":
        return QpSolver().solve(problem)
    return compiled._core.solve_qp(H, g, problem.A, problem.b, C, u, problem.lower, problem.upper)


def projection(x0: np.ndarray, a: np.ndarray, u: float) -> np.ndarray:
    """The closest point to ``x0`` with a·x ≤ u, in closed form."""
    return x0 - max(a @ x0 - u, 0.0) / (a @ a) * a


def test_a_row_nearly_parallel_to_a_tighter_one_is_left_out():
    tilted = np.array([1.0, 0.02])  # cosine 0.9998 with the first row
    C = np.array([[1.0, 0.0], tilted * 2.0, [0.0, 1.0], [0.0, 0.0], [-1.0, 0.0]])
    u = np.array([1.0, 2.2, 3.0, 1.0, 1.0])
    assert tilted[0] / np.linalg.norm(tilted) > SCREEN_COSINE
    # the tilted row (its plane 1.1 from the origin, the first's 1.0) is left out; the row of
    # zeros, the orthogonal row and the opposite one stay
    np.testing.assert_array_equal(screened_rows(C, u), [0, 2, 3, 4])
    # the tighter of the two goes first whatever their order
    np.testing.assert_array_equal(screened_rows(C[[1, 0]], u[[1, 0]]), [1])


@pytest.mark.parametrize("backend", SOLVERS)
def test_a_row_left_out_that_the_solution_violates_is_put_back(backend):
    """Row 0 is tighter at the origin, so row 1 is left out; but toward x0 row 1 binds: the
    first solution (1, 100) violates it, and the solver solves again with both rows."""
    x0 = np.array([5.0, 100.0])
    C = np.array([[1.0, 0.0], [1.0, 0.02]])
    u = np.array([1.0, 1.05])
    np.testing.assert_array_equal(screened_rows(C, u), [0])
    x = solve(backend, np.eye(2), -x0, C, u)
    expected = projection(x0, C[1], u[1])  # row 0 holds there with room to spare
    assert C[0] @ expected < u[0]
    assert (C @ x - u).max() <= 1e-9  # without the second solve row 1 is violated by 1.95
    np.testing.assert_allclose(x, expected, atol=ACCURACY)


@pytest.mark.parametrize("backend", SOLVERS)
def test_a_row_left_out_that_holds_leaves_the_minimiser_unchanged(backend):
    x0 = np.array([5.0, -100.0])  # toward here row 0 binds and row 1 holds at its solution
    C = np.array([[1.0, 0.0], [1.0, 0.02]])
    u = np.array([1.0, 1.05])
    x = solve(backend, np.eye(2), -x0, C, u)
    np.testing.assert_allclose(x, projection(x0, C[0], u[0]), atol=ACCURACY)
    assert (C @ x - u).max() <= 1e-9


# Two of a 1,000-trial tuning study of s4-gaze whose runs fell back to a lower rung in some periods
# while the linear gaze term's slack carried the cost β itself and ProxQP kept the scaling of the
# stiff start all along the relaxation's sweep (solver/terms/human.py, QpSolver._solve).
STIFF_TO_SOFT = [
    {
        "manipulability.alpha": 95.56492296145994,
        "human.beta": 802.3409692963318,
        "human.approach": "linear",
        "relaxation.t_rho": 2.4060271795493424,
        "relaxation.q_low": 0.0012376817075959346,
        "relaxation.e_max": 0.24017233397365198,
    },
    {
        "manipulability.alpha": 5017.502852824769,
        "human.beta": 4124.366059416146,
        "human.approach": "linear",
        "relaxation.t_rho": 2.1383867841751374,
        "relaxation.q_low": 0.0012376817075959346,
        "relaxation.e_max": 0.17748745516109887,
    },
]


@pytest.mark.parametrize("backend", SOLVERS)
@pytest.mark.parametrize("settings", STIFF_TO_SOFT, ids=["beta 802", "beta 4124"])
def test_a_linear_gaze_term_through_the_relaxation_sweep_solves_every_period(backend, settings, monkeypatch):
    if backend == "python":
        monkeypatch.setenv("COBOT_BACKEND", "python")
    data = apply_settings(scenario.read("s4-gaze").data, settings)
    result = runner.run(scenario.validate(data))
    assert result["summary"]["fallbacks"] == 0
    assert result["summary"]["final_position_error"] < 1e-3
