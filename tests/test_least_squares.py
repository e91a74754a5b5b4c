"""The least-norm solve relaxation and monitoring share (solver/least_squares.py), against numpy's
lstsq: the closed form where J Jᵀ is well conditioned, lstsq itself elsewhere."""

import numpy as np
import pytest

from solver.least_squares import least_norm


def test_a_well_conditioned_j_gets_lstsqs_solution_in_closed_form(monkeypatch):
    rng = np.random.default_rng(5)
    cases = [(rng.normal(size=(6, 7)), rng.normal(size=6)) for _ in range(200)]
    expected = [np.linalg.lstsq(J, rhs, rcond=None)[0] for J, rhs in cases]
    monkeypatch.setattr(np.linalg, "lstsq", lambda *a, **k: pytest.fail("the SVD ran"))
    for (J, rhs), x in zip(cases, expected):
        np.testing.assert_allclose(least_norm(J, rhs, rcond=None), x, rtol=0, atol=1e-11 * max(1.0, np.abs(x).max()))


@pytest.mark.parametrize("rcond", [None, 1e-10])
def test_near_a_singularity_the_svd_decides_the_rank(rcond, monkeypatch):
    """J = U diag(1, 0.8, 0.5, 0.3, 0.2, σ) Vᵀ: the closed form while its residual shows it
    accurate (σ = 1e-3, cond 1e3: within 1e-10 of lstsq), lstsq itself from σ = 1e-6 (its
    residual 3e-6) to rank 5."""
    rng = np.random.default_rng(6)
    U, _, Vt = np.linalg.svd(rng.normal(size=(6, 7)), full_matrices=False)
    real, calls = np.linalg.lstsq, []
    monkeypatch.setattr(np.linalg, "lstsq", lambda *a, **k: calls.append(1) or real(*a, **k))
    for smallest, svd in ((1e-3, False), (1e-6, True), (1e-14, True), (0.0, True)):
        J = U @ np.diag([1.0, 0.8, 0.5, 0.3, 0.2, smallest]) @ Vt
        rhs = rng.normal(size=6)
        expected, calls[:] = real(J, rhs, rcond=rcond)[0], []
        x = least_norm(J, rhs, rcond)
        assert bool(calls) == svd, smallest
        np.testing.assert_allclose(x, expected, rtol=0, atol=1e-10 * np.abs(expected).max())
