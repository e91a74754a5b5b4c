"""The solution of least norm that relaxation's return and speed and separation monitoring share
(docs/method.md §5.1, §10), as core/least_squares.hpp computes it."""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_triangular

# Where the Cholesky factor L of J Jᵀ has its smallest diagonal at least this share of its largest,
# J Jᵀ is well conditioned enough (cond(J Jᵀ) about 1e4 or less) for x = Jᵀ (J Jᵀ)⁻¹ rhs to be
# accurate to about 1e-12; else the SVD decides the rank.
WELL_CONDITIONED = 1e-2


def least_norm(J: np.ndarray, rhs: np.ndarray, rcond: float | None) -> np.ndarray:
    """x = J⁺ rhs: numpy.linalg.lstsq's solution of least norm, the singular values at most
    ``rcond``·σ_max dropped (None: numpy's default, ε·max(J's shape)).

    A J of full row rank, well conditioned (:data:`WELL_CONDITIONED`), has that solution in
    closed form, x = Jᵀ (J Jᵀ)⁻¹ rhs, from the Cholesky factor of J Jᵀ: at about a thirtieth of
    an SVD's cost, which it is for the core's period (docs/benchmark.md). Elsewhere (near a
    singularity, more columns than rows, a non-finite J) it is lstsq itself.

    Raises:
        numpy.linalg.LinAlgError: as lstsq does, for a J that is not finite.
    """
    if J.shape[0] <= J.shape[1] and np.isfinite(J).all() and np.isfinite(rhs).all():
        try:
            L = np.linalg.cholesky(J @ J.T)
        except np.linalg.LinAlgError:
            L = None
        if L is not None and np.diag(L).min() >= WELL_CONDITIONED * np.diag(L).max():
            y = solve_triangular(L, rhs, lower=True)
            return J.T @ solve_triangular(L.T, y, lower=False)
    return np.linalg.lstsq(J, rhs, rcond=rcond)[0]
