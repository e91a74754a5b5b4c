"""The QP of one period: the variable layout, the terms' blocks, their stacking and ProxQP.

    minimize ½ Zᵀ H Z + gᵀ Z  s.t.  A Z = b,  C Z ≤ u,  Z⁻ ≤ Z ≤ Z⁺      (FORMULATION §2)

``Z = [qd; slacks]``; only :class:`Layout` knows where each column lives.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from proxsuite import proxqp

INFINITY = 1e20  # what ProxQP takes as an absent bound


class Layout:
    """The columns of Z: joint velocities first, then the slacks the terms ask for.

    Args:
        nv: number of joint velocities.
    """

    def __init__(self, nv: int):
        self.nv = nv
        self.size = nv
        self._columns: dict[str, slice] = {"qd": slice(0, nv)}

    def add(self, name: str, size: int) -> slice:
        """Reserves ``size`` slack columns under ``name`` and returns them."""
        self._columns[name] = slice(self.size, self.size + size)
        self.size += size
        return self._columns[name]

    def __getitem__(self, name: str) -> slice:
        return self._columns[name]

    def __contains__(self, name: str) -> bool:
        return name in self._columns

    @property
    def qd(self) -> slice:
        return self._columns["qd"]

    def rows(self, count: int) -> np.ndarray:
        """A (count, size) zero matrix for constraint rows."""
        return np.zeros((count, self.size))

    def cost(self) -> tuple[np.ndarray, np.ndarray]:
        """A zero Hessian (size × size) and gradient (size)."""
        return np.zeros((self.size, self.size)), np.zeros(self.size)

    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds that bound nothing."""
        return np.full(self.size, -INFINITY), np.full(self.size, INFINITY)


@dataclass
class QpBlock:
    """What one term adds to the QP; every field is optional.

    Attributes:
        H, g: cost (size × size, size).
        A, b: equality rows A Z = b.
        C, u: inequality rows C Z ≤ u.
        lower, upper: box bounds on Z.
        info: what the term measured this period, for results and the app.
    """

    H: np.ndarray | None = None
    g: np.ndarray | None = None
    A: np.ndarray | None = None
    b: np.ndarray | None = None
    C: np.ndarray | None = None
    u: np.ndarray | None = None
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    info: dict = field(default_factory=dict)


@dataclass
class QpProblem:
    """All blocks stacked (FORMULATION §8)."""

    H: np.ndarray
    g: np.ndarray
    A: np.ndarray
    b: np.ndarray
    C: np.ndarray
    u: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    @classmethod
    def stack(cls, layout: Layout, blocks: list[QpBlock]) -> QpProblem:
        H, g = layout.cost()
        lower, upper = layout.box()
        for block in blocks:
            if block.H is not None:
                H += block.H
            if block.g is not None:
                g += block.g
            if block.lower is not None:
                lower = np.maximum(lower, block.lower)
            if block.upper is not None:
                upper = np.minimum(upper, block.upper)

        def rows(matrix: str, vector: str):
            parts = [(getattr(b, matrix), getattr(b, vector)) for b in blocks if getattr(b, matrix) is not None]
            if not parts:
                return layout.rows(0), np.zeros(0)
            return np.vstack([m for m, _ in parts]), np.concatenate([v for _, v in parts])

        A, b = rows("A", "b")
        C, u = rows("C", "u")
        return cls(H, g, A, b, C, u, lower, upper)

    def violation(self, z: np.ndarray) -> float:
        """Largest violation of any constraint by ``z`` (0 when feasible)."""
        worst = [0.0, np.max(self.lower - z, initial=0.0), np.max(z - self.upper, initial=0.0)]
        if len(self.b):
            worst.append(np.max(np.abs(self.A @ z - self.b)))
        if len(self.u):
            worst.append(np.max(self.C @ z - self.u, initial=0.0))
        return float(max(worst))


class QpSolver:
    """Dense ProxQP, warm started from the previous period while the dimensions hold.

    Args:
        eps_abs: absolute tolerance of ProxQP.
        max_iter: iteration cap; reaching it counts as a failure.
    """

    def __init__(self, eps_abs: float = 1e-9, max_iter: int = 200):
        self.eps_abs = eps_abs
        self.max_iter = max_iter
        self._qp = None
        self._dims = None

    def solve(self, problem: QpProblem) -> np.ndarray | None:
        """The minimiser, or None when ProxQP does not report it solved.

        Warm starts from the previous period; when that does not converge (the slack
        weights can change by orders of magnitude between periods, FORMULATION §5), it
        solves again from a cold start before giving up.
        """
        dims = (len(problem.g), len(problem.b), len(problem.u))
        data = (
            problem.H,
            problem.g,
            problem.A,
            problem.b,
            problem.C,
            np.full(dims[2], -INFINITY),
            problem.u,
            problem.lower,
            problem.upper,
        )
        if dims == self._dims:
            self._qp.update(*data)
            self._qp.solve()
            if self._solved():
                return self._qp.results.x.copy()
        self._qp = proxqp.dense.QP(*dims, True)
        self._qp.settings.eps_abs = self.eps_abs
        self._qp.settings.eps_rel = 0.0
        self._qp.settings.max_iter = self.max_iter
        self._qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self._qp.init(*data)
        self._qp.solve()
        if not self._solved():
            self._dims = None
            return None
        self._dims = dims
        return self._qp.results.x.copy()

    def _solved(self) -> bool:
        return self._qp.results.info.status == proxqp.QPSolverOutput.PROXQP_SOLVED
