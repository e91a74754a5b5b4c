"""The QP solver's row screening (docs/method.md §2): rows nearly parallel to a tighter one are
left out, and put back when the solution violates them, in the Python reference and the core."""

import numpy as np
import pytest

from solver import compiled
from solver.qp import INFINITY, SCREEN_COSINE, QpProblem, QpSolver, screened_rows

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
