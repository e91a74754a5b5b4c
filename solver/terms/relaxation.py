"""Trajectory relaxation: a slack δ ∈ R⁶ on the tracking rows (FORMULATION §5)."""

from __future__ import annotations

import numpy as np

from solver.kinematics import KinematicState
from solver.params import Parameter
from solver.qp import Layout, QpBlock
from solver.terms.base import Period, Term

# When the fallback ladder forces relaxation on (FORMULATION §8) the arm tracks in the
# least-squares sense: a weight that still dwarfs Q = q_weight·I, and a bound that
# never binds. (Q_high = 1e8 with unbounded slacks stalls ProxQP.)
FALLBACK_WEIGHT = 1e4
FALLBACK_BOUND = 1e3  # [m/s, rad/s]


def quintic(x: float) -> float:
    """σ(x) = 10x³ − 15x⁴ + 6x⁵ on x clamped to [0, 1]."""
    x = min(max(x, 0.0), 1.0)
    return x**3 * (10 - 15 * x + 6 * x**2)


def stiffness(t: float, duration: float, t_rho: float, q_low: float, q_high: float) -> float:
    """f_e(t): Q_high at both ends of the trajectory, Q_low between (FORMULATION §5).

    ``t_rho`` is capped at half the duration, so short trajectories still start and end stiff.
    """
    t_rho = min(t_rho, duration / 2)
    if t <= t_rho:
        return q_high + (q_low - q_high) * quintic(t / t_rho)
    if t >= duration - t_rho:
        return q_low + (q_high - q_low) * quintic((t - (duration - t_rho)) / t_rho)
    return q_low


class Relaxation(Term):
    """Cost ½ f_e(t) ‖δ‖², bounds |δ| ≤ δ⁺; the tracking rows become J qd + δ = ṙ.

    With several end effectors δ has six rows per end effector, each bounded by the same δ⁺.
    """

    section = "relaxation"
    doc = "Let the end effector leave the path in mid-trajectory and come back to it by the end."
    parameters = [
        Parameter("enabled", False, "whether the trajectory may be relaxed"),
        Parameter(
            "t_rho",
            1.0,
            "T_ρ: time to go from stiff to relaxed and back [s]",
            1e-3,
            100.0,
            unit="s",
            slider=(0.05, 5.0),
        ),
        Parameter(
            "q_low", 0.01, "Q_low: slack weight in the relaxed window (lower lets the EE wander)", 1e-6, 1e10, log=True
        ),
        Parameter("q_high", 1e8, "Q_high: slack weight at the start and end (keeps δ ≈ 0 there)", 1e-6, 1e12, log=True),
        Parameter(
            "bound",
            [20.0] * 6,
            "slack bound δ⁺ per row [m/s, rad/s]: the deviation is at most T·δ⁺",
            0.0,
            1e4,
            length=6,
        ),
    ]

    def active(self, period: Period) -> bool:
        return self.values["enabled"] or period.force_relaxation

    def reserve(self, period: Period, layout: Layout) -> None:
        if self.active(period):
            layout.add("relaxation", 6 * period.tasks)

    def weight(self, period: Period) -> float:
        """Q_δ's diagonal this period (FORMULATION §5)."""
        v = self.values
        if period.force_relaxation:
            return FALLBACK_WEIGHT
        return stiffness(period.t, period.duration, v["t_rho"], v["q_low"], v["q_high"])

    def block(self, state: KinematicState, period: Period, layout: Layout) -> QpBlock | None:
        if not self.active(period):
            return None
        bound = FALLBACK_BOUND if period.force_relaxation else np.array(self.values["bound"] * period.tasks)
        return QpBlock(H={"relaxation": self.weight(period)}, lower={"relaxation": -bound}, upper={"relaxation": bound})
