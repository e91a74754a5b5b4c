"""The solution of least norm that relaxation's return and speed and separation monitoring share
(docs/method.md §5.1, §10), as core/least_squares.hpp computes it."""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_triangular

# The closed form is kept where it solves J x = rhs to this share of ‖rhs‖: its error in x is of
# the same order (eps·cond(J)², about 1e-10 at cond(J) = 1e4); else the SVD decides the rank.
RESIDUAL = 1e-10


def least_norm(J: np.ndarray, rhs: np.ndarray, rcond: float | None) -> np.ndarray:
    """x = J⁺ rhs: numpy.linalg.lstsq's solution of least norm, the singular values at most
    ``rcond``·σ_max dropped (None: numpy's default, ε·max(J's shape)).

    A J of full row rank, well conditioned, has that solution in closed form, x = Jᵀ (J Jᵀ)⁻¹ rhs,
    from the Cholesky factor of J Jᵀ, at about a thirtieth of an SVD's cost (docs/benchmark.md);
    it is kept where its residual ‖J x − rhs‖ is at most :data:`RESIDUAL`·‖rhs‖. Elsewhere (near
    a singularity, more rows than columns, a J or rhs that is not finite) it is lstsq itself.

    Raises:
        numpy.linalg.LinAlgError: as lstsq does, for a J that is not finite.
    """
    if J.shape[0] <= J.shape[1] and np.isfinite(J).all() and np.isfinite(rhs).all():
        try:
            L = np.linalg.cholesky(J @ J.T)
        except np.linalg.LinAlgError:
            L = None
        if L is not None:
            x = J.T @ solve_triangular(L.T, solve_triangular(L, rhs, lower=True), lower=False)
            if np.linalg.norm(J @ x - rhs) <= RESIDUAL * np.linalg.norm(rhs):
                return x
    return np.linalg.lstsq(J, rhs, rcond=rcond)[0]
