"""Trajectory relaxation: a slack δ ∈ R⁶ on the tracking rows (docs/method.md §5)."""

from __future__ import annotations

import numpy as np

from solver.kinematics import KinematicState
from solver.least_squares import least_norm
from solver.params import Parameter
from solver.qp import Layout, QpBlock
from solver.terms.base import Period, Term
from solver.terms.tracking import held_slack, task_rows

# When the fallback ladder forces relaxation on (docs/method.md §12) the arm tracks in the
# least-squares sense: a weight that still dwarfs Q = q_weight·I, and a bound that
# never binds. (Q_high = 1e8 with unbounded slacks stalls ProxQP.)
STIFF_WEIGHT = 1e4
FALLBACK_BOUND = 1e3  # [m/s, rad/s]
APPROACH_GAIN = 10.0  # ξ_e [1/s]: the deviation nears its envelope no faster than ξ_e·(room left)
# The hand speed and acceleration that the return to the path may ask of the arm, per row of
# the deviation: well inside what Baxter's and Panda's arms reach at their hands.
RETURN_SPEED = 0.5  # [m/s, rad/s]
RETURN_ACCELERATION = 0.5  # [m/s², rad/s²]
QUINTIC_PEAK_RATE = 15 / 8  # max σ'(x)
QUINTIC_PEAK_CURVATURE = 10 / np.sqrt(3)  # max |σ''(x)|
RETURN_ORDER = 3  # c: in the closing ramp the deviation shrinks no faster than (time left)^c


def quintic(x: float) -> float:
    """σ(x) = 10x³ − 15x⁴ + 6x⁵ on x clamped to [0, 1]."""
    x = min(max(x, 0.0), 1.0)
    return x**3 * (10 - 15 * x + 6 * x**2)


def ramp(t: float, duration: float, t_rho: float) -> float:
    """How far the trajectory is into its relaxed window: 0 at both ends, 1 between, with
    quintic ramps of ``t_rho`` [s] (docs/method.md §5).

    ``t_rho`` is capped at half the duration, so short trajectories still start and end stiff.
    """
    t_rho = min(t_rho, duration / 2)
    if t_rho <= 0.0:
        return 0.0
    return quintic(t / t_rho) - ramp_down(t, duration, t_rho)


def approach_box(hold: np.ndarray, envelope: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Until the closing ramp: δ within ±envelope, approached no faster than APPROACH_GAIN
    times the room left, so that the hand reaches the envelope's edge at rest."""
    gain = APPROACH_GAIN * dt
    return hold - gain * (envelope + hold), hold + gain * (envelope - hold)


def return_box(hold: np.ndarray, t: float, duration: float, t_rho: float, step: float) -> tuple[np.ndarray, np.ndarray]:
    """In the closing ramp each row of the deviation keeps its sign and shrinks at least as
    the closing quintic does, and by no more than the fraction c·T/τ of what is left, with τ
    the time left and ``step`` the trajectory time this period advances [s]."""
    left = duration - t
    now, then = 1.0 - ramp_down(t, duration, t_rho), 1.0 - ramp_down(t + step, duration, t_rho)
    most = then / now if now > 0 else 0.0
    least = min(max(1.0 - RETURN_ORDER * step / left, 0.0), most) if left > 0 else 0.0
    return np.minimum(least * hold, most * hold), np.maximum(least * hold, most * hold)


def return_reach(t_rho: float) -> float:
    """The largest deviation [m, rad] per row that the closing ramp's quintic brings back in
    ``t_rho`` [s] within RETURN_SPEED and RETURN_ACCELERATION (docs/method.md §5.1)."""
    return min(RETURN_SPEED * t_rho / QUINTIC_PEAK_RATE, RETURN_ACCELERATION * t_rho**2 / QUINTIC_PEAK_CURVATURE)


def ramp_down(t: float, duration: float, t_rho: float) -> float:
    """σ of the closing ramp: 0 until T_f − T_ρ, 1 at T_f."""
    return quintic((t - (duration - t_rho)) / t_rho)


def stiffness(t: float, duration: float, t_rho: float, q_low: float, q_high: float, profile: str = "log") -> float:
    """f_e(t): Q_high at both ends of the trajectory, Q_low between (docs/method.md §5).

    ``profile`` ``"log"`` runs the quintic in log f_e, where the weight acts (it spans orders
    of magnitude); ``"value"`` is the papers' quintic in f_e itself, which stays within a few
    orders of Q_high until the ramp's last moments.
    """
    s = ramp(t, duration, t_rho)
    if profile == "value":
        return q_high + (q_low - q_high) * s
    return q_low**s * q_high ** (1.0 - s)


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
            "profile",
            "log",
            "how the weight moves between Q_high and Q_low: the quintic in log f_e, or in f_e (the papers')",
            choices=("log", "value"),
        ),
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
        """Q_δ's diagonal this period (docs/method.md §5)."""
        v = self.values
        if period.force_relaxation:
            return STIFF_WEIGHT * period.q_weight
        weight = stiffness(period.t, period.duration, v["t_rho"], v["q_low"], v["q_high"], v["profile"])
        return min(weight, STIFF_WEIGHT * period.q_weight)

    def deviation_bound(self, state: KinematicState, period: Period) -> tuple[np.ndarray, np.ndarray]:
        """The box on δ this period (docs/method.md §5.1), per row."""
        v = self.values
        t_rho = min(v["t_rho"], period.duration / 2)
        bound = np.minimum(v["bound"] * period.tasks, return_reach(t_rho) / period.dt)
        envelope = bound * ramp(period.t, period.duration, t_rho)
        if period.qd_previous is None or not period.references:  # a caller without the state
            return -envelope, envelope
        # δ = e/T holds today's deviation e: r(t) seen from where the hand is.
        hold = np.clip(held_slack(state, period), -bound, bound)
        if period.t < period.duration - t_rho:
            lower, upper = approach_box(hold, envelope, period.dt)
        else:
            lower, upper = return_box(hold, period.t, period.duration, t_rho, period.task_scale * period.dt)
        lower, upper = np.maximum(lower, -bound), np.minimum(upper, bound)
        reached = self.reachable(state, period, np.clip(hold, lower, upper))
        return np.minimum(lower, reached), np.maximum(upper, reached)

    @staticmethod
    def reachable(state: KinematicState, period: Period, wanted: np.ndarray) -> np.ndarray:
        """The slack the arm gets when it heads for ``wanted`` from its previous command, as far
        as this period's joint box lets it: a joint velocity in the box, so a box on δ that
        holds this slack never makes the QP infeasible (docs/method.md §5.1)."""
        J, r_dot = task_rows(state, period)
        qd = np.minimum(np.maximum(period.qd_previous, period.qd_lower), period.qd_upper)
        step = least_norm(J, r_dot - wanted - J @ qd, rcond=None)
        room = np.where(step > 0, period.qd_upper - qd, period.qd_lower - qd)
        moving = step != 0
        fraction = min(1.0, float(np.min(room[moving] / step[moving]))) if moving.any() else 0.0
        return r_dot - J @ (qd + fraction * step)

    def block(self, state: KinematicState, period: Period, layout: Layout) -> QpBlock | None:
        if not self.active(period):
            return None
        if period.force_relaxation:
            lower, upper = -FALLBACK_BOUND, FALLBACK_BOUND
        else:
            lower, upper = self.deviation_bound(state, period)
        return QpBlock(H={"relaxation": self.weight(period)}, lower={"relaxation": lower}, upper={"relaxation": upper})
