"""The QP of one period: the variable layout, the terms' blocks, their stacking and ProxQP.

    minimize ½ Zᵀ H Z + gᵀ Z  s.t.  A Z = b,  C Z ≤ u,  Z⁻ ≤ Z ≤ Z⁺      (docs/method.md §2)

``Z = [qd; slacks]``; only :class:`Layout` knows where each column lives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from proxsuite import proxqp

INFINITY = 1e20  # what ProxQP takes as an absent bound
INFEASIBILITY_TOLERANCE = 1e-12  # ProxQP's eps_primal_inf and eps_dual_inf
DENSE_BACKEND = proxqp.dense.DenseBackend.PrimalDualLDLT  # see QpSolver._solve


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


@dataclass
class QpBlock:
    """What one term adds to the QP, keyed by the layout's column names; every field is optional.

    A piece is a matrix on the named columns, or a number standing for that times the identity.

    Attributes:
        H, g: cost pieces on the diagonal blocks {columns: (k, k) or number} and {columns: (k,)}.
        A, b: equality rows A Z = b: {columns: (r, k) or number} and (r,).
        C, u: inequality rows C Z ≤ u, likewise.
        lower, upper: box bounds on Z {columns: (k,) or number}.
        info: what the term measured this period, for results and the app.
    """

    H: dict = field(default_factory=dict)
    g: dict = field(default_factory=dict)
    A: dict = field(default_factory=dict)
    b: np.ndarray | None = None
    C: dict = field(default_factory=dict)
    u: np.ndarray | None = None
    lower: dict = field(default_factory=dict)
    upper: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)


def _add(matrix: np.ndarray, rows: slice, columns: slice, piece) -> None:
    """matrix[rows, columns] += piece; a number stands for that times the identity."""
    if isinstance(piece, (int, float)):  # on the block's diagonal, a strided view of the whole matrix
        width = matrix.shape[1]
        first = rows.start * width + columns.start
        matrix.ravel()[first : first + (columns.stop - columns.start) * (width + 1) : width + 1] += piece
    else:
        matrix[rows, columns] += piece


@dataclass
class QpProblem:
    """All blocks stacked (docs/method.md §12)."""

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
        """Fills zero matrices in place, each piece on its columns' slice: equality rows in block
        order, then inequality rows, then the cost and the box."""
        size = layout.size
        H, g = np.zeros((size, size)), np.zeros(size)
        lower, upper = np.full(size, -INFINITY), np.full(size, INFINITY)
        equalities = [(block.A, block.b) for block in blocks if block.b is not None]
        inequalities = [(block.C, block.u) for block in blocks if block.u is not None]
        parts = equalities + inequalities
        rhs = np.concatenate([vector for _, vector in parts]) if parts else np.zeros(0)
        rows = np.zeros((len(rhs), size))
        start = 0
        for pieces, vector in parts:
            span = slice(start, start + len(vector))
            for name, piece in pieces.items():
                _add(rows, span, layout[name], piece)
            start = span.stop
        for block in blocks:
            for name, piece in block.H.items():
                _add(H, layout[name], layout[name], piece)
            for name, piece in block.g.items():
                g[layout[name]] += piece
            for name, piece in block.lower.items():
                bound = lower[layout[name]]
                np.maximum(bound, piece, out=bound)
            for name, piece in block.upper.items():
                bound = upper[layout[name]]
                np.minimum(bound, piece, out=bound)
        n_eq = sum(len(vector) for _, vector in equalities)
        return cls(H, g, rows[:n_eq], rhs[:n_eq], rows[n_eq:], rhs[n_eq:], lower, upper)

    def finite(self) -> bool:
        """Whether the cost and every constraint row are finite (a NaN joint makes them NaN)."""
        # One sum per array: NaN and ±inf propagate, and finite entries are far too small to overflow.
        return math.isfinite(
            sum(float(np.add.reduce(x, None)) for x in (self.H, self.g, self.A, self.b, self.C, self.u))
        )

    def violation(self, z: np.ndarray) -> float:
        """Largest violation of any constraint by ``z`` (0 when feasible)."""
        worst = [0.0, (self.lower - z).max(), (z - self.upper).max()]
        if len(self.b):
            worst.append(np.abs(self.A @ z - self.b).max())
        if len(self.u):
            worst.append((self.C @ z - self.u).max())
        return float(max(worst))


ROW_CHUNK = 4  # inequality rows are padded to a multiple of this (see QpSolver)
SCREEN_COSINE = 0.999  # a row this close in direction to a tighter one is left out (see screened_rows)
SCALE_DRIFT = 10.0  # a cost weight moved this much since ProxQP equilibrated the problem: again (see QpSolver)
DIAGONAL_FLOOR = 1e-12  # H's zero diagonal entries count as this there


def screened_rows(C: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The rows of ``C Z ≤ u`` handed to ProxQP first, in their order (docs/method.md §2).

    Rows are taken tightest first (the smallest ``u_i / ‖C_i‖``, the plane nearest Z = 0); a row
    whose direction is within :data:`SCREEN_COSINE` of a row already taken is left out. The
    neighbouring capsules of a link against one body part give such near-parallel rows, which
    leave ProxQP's active KKT system nearly singular; :meth:`QpSolver.solve` puts every row back
    when its solution violates one it left out, so the minimiser is the same. Rows of zeros are
    always kept.
    """
    norms = np.linalg.norm(C, axis=1)
    moving = norms > 0.0
    directions = C[moving] / norms[moving, None]
    tightness = np.full(len(u), -np.inf)
    tightness[moving] = u[moving] / norms[moving]
    position = np.cumsum(moving) - 1  # row i's index among the non-zero rows
    kept, taken = [], []
    for i in np.argsort(tightness, kind="stable"):
        if not moving[i]:
            kept.append(i)
        elif not taken or (directions[taken] @ directions[position[i]]).max() <= SCREEN_COSINE:
            kept.append(i)
            taken.append(position[i])
    return np.sort(np.array(kept, dtype=int))


class QpSolver:
    """Dense ProxQP, warm started from the previous period while the dimensions hold.

    The number of obstacle rows changes as pairs come within d_i and leave; so that this does
    not force a cold start, the inequality rows are padded with empty ones (0 ≤ +∞) up to a
    capacity that only grows, in chunks of :data:`ROW_CHUNK`.

    Args:
        eps_abs: absolute tolerance of ProxQP.
        max_iter: iteration cap; reaching it counts as a failure.
    """

    def __init__(self, eps_abs: float = 1e-9, max_iter: int = 200):
        self.eps_abs = eps_abs
        self.max_iter = max_iter
        self._qp = None
        self._dims = None
        self._scaled = None  # H's diagonal (at least DIAGONAL_FLOOR) when ProxQP last equilibrated

    def solve(self, problem: QpProblem) -> np.ndarray | None:
        """The minimiser, or None when ProxQP does not report it solved.

        ProxQP first solves with the :func:`screened_rows` only; when that solution violates
        a row left out by more than ``eps_abs`` (ProxQP's own feasibility tolerance), it solves
        again with every row. Warm starts from the previous period; when that does not converge
        (the slack weights can change by orders of magnitude between periods, docs/method.md
        §5), it solves again from a cold start before giving up.
        """
        rows = screened_rows(problem.C, problem.u)
        z = self._solve(problem, rows)
        if z is None or len(rows) == len(problem.u):
            return z
        left_out = np.setdiff1d(np.arange(len(problem.u)), rows)
        if (problem.C[left_out] @ z - problem.u[left_out]).max() <= self.eps_abs:
            return z
        return self._solve(problem, np.arange(len(problem.u)))

    def _solve(self, problem: QpProblem, rows: np.ndarray) -> np.ndarray | None:
        """ProxQP on ``problem`` with only its inequality ``rows``."""
        size, n_eq, n_in = len(problem.g), len(problem.b), len(rows)
        warm = self._dims is not None and self._dims[:2] == (size, n_eq) and n_in <= self._dims[2]
        capacity = self._dims[2] if warm else -(-n_in // ROW_CHUNK) * ROW_CHUNK
        C, u = problem.C[rows], problem.u[rows]
        if n_in < capacity:
            C = np.vstack((C, np.zeros((capacity - n_in, size))))
            u = np.concatenate((u, np.full(capacity - n_in, INFINITY)))
        data = (
            problem.H,
            problem.g,
            problem.A,
            problem.b,
            C,
            np.full(capacity, -INFINITY),
            u,
            problem.lower,
            problem.upper,
        )
        if warm:
            # ProxQP equilibrates the problem (Ruiz) at the cold start and keeps that scaling on
            # warm starts. The relaxation's weight sweeps 1e8 → Q_low over T_ρ (docs/method.md
            # §5): with the scaling of the stiff start, a linear gaze term took thousands of
            # iterations a period (up to 30 ms). So it scales again once a weight has moved by
            # SCALE_DRIFT, every few periods of the sweep.
            diagonal = np.maximum(np.diag(problem.H), DIAGONAL_FLOOR)
            ratio = diagonal / self._scaled
            refresh = bool((ratio > SCALE_DRIFT).any() or (ratio < 1 / SCALE_DRIFT).any())
            if refresh:
                self._scaled = diagonal
            self._qp.update(*data, update_preconditioner=refresh)
            self._qp.solve()
            if self._solved():
                return self._qp.results.x.copy()
        # The KKT system with its active rows, chosen outright: ProxQP's automatic choice, a flop
        # estimate that counts every row as active, takes the primal factorisation once the rows
        # outnumber about three times the variables (monitoring), where that is 1.2x slower here.
        self._qp = proxqp.dense.QP(size, n_eq, capacity, True, proxqp.dense.HessianType.Dense, DENSE_BACKEND)
        self._qp.settings.eps_abs = self.eps_abs
        self._qp.settings.eps_rel = 0.0
        self._qp.settings.max_iter = self.max_iter
        # ProxQP's default infeasibility test (1e-4) declares feasible QPs with a stiff slack
        # weight and a narrow slack box infeasible after a few iterations; at 1e-12 only a
        # truly infeasible QP stops it early.
        self._qp.settings.eps_primal_inf = INFEASIBILITY_TOLERANCE
        self._qp.settings.eps_dual_inf = INFEASIBILITY_TOLERANCE
        self._qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self._qp.init(*data)
        self._scaled = np.maximum(np.diag(problem.H), DIAGONAL_FLOOR)
        self._qp.solve()
        if not self._solved():
            self._dims = None
            return None
        self._dims = (size, n_eq, capacity)
        return self._qp.results.x.copy()

    def _solved(self) -> bool:
        return self._qp.results.info.status == proxqp.QPSolverOutput.PROXQP_SOLVED
