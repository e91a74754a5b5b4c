"""Joint position and velocity limits merged into one box: the velocity damper (FORMULATION §3)."""

from __future__ import annotations

import numpy as np

from solver.errors import ScenarioError
from solver.kinematics import KinematicState
from solver.params import Parameter
from solver.qp import Layout, QpBlock
from solver.terms.base import Period, Term


def velocity_box(q, q_min, q_max, v_max, rho_i, rho_s, xi, dt):
    """Bounds on qd that slow every joint to rest at ρ_s from its limit (FORMULATION §3).

    The bounds never exclude qd = 0 and never let T·qd step past a hard limit.

    Args:
        q, q_min, q_max: configuration and limits [rad].
        v_max: velocity limits [rad/s].
        rho_i, rho_s: influence and safety margins [rad].
        xi: damper gain [1/s].
        dt: period [s].

    Returns:
        (lower, upper) [rad/s].
    """
    to_min, to_max = q - q_min, q_max - q
    damped_low = -xi * (to_min - rho_s) / (rho_i - rho_s)
    damped_high = xi * (to_max - rho_s) / (rho_i - rho_s)
    lower = np.where(to_min < rho_i, np.maximum(-v_max, damped_low), -v_max)
    upper = np.where(to_max < rho_i, np.minimum(v_max, damped_high), v_max)
    lower = np.maximum(lower, -to_min / dt)
    upper = np.minimum(upper, to_max / dt)
    return np.minimum(lower, 0.0), np.maximum(upper, 0.0)


class JointLimits(Term):
    """The velocity damper as a box on qd."""

    section = "joint_limits"
    doc = "Slow each joint to rest at the safety margin ρ_s from its limit, starting at ρ_i."
    parameters = [
        Parameter("rho_i", 0.2, "influence margin ρ_i: damping starts this far from a limit [rad]", 1e-3, 1.0),
        Parameter("rho_s", 0.02, "safety margin ρ_s: joints come to rest this far from a limit [rad]", 0.0, 0.5),
        Parameter("xi", 1.0, "damper gain ξ_q [1/s]", 1e-3, 100.0, log=True),
    ]

    def check(self, values):
        if values["rho_s"] >= values["rho_i"]:
            raise ScenarioError(
                "joint_limits.rho_s",
                f"must be below joint_limits.rho_i (got rho_s={values['rho_s']}, rho_i={values['rho_i']})",
            )

    def bounds(self, state: KinematicState, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """The box on qd at ``state`` (also what every command is clipped to)."""
        robot, v = state.robot, self.values
        return velocity_box(state.q, robot.q_min, robot.q_max, robot.v_max, v["rho_i"], v["rho_s"], v["xi"], dt)

    def block(self, state: KinematicState, period: Period, layout: Layout) -> QpBlock:
        lower, upper = layout.box()
        lower[layout.qd], upper[layout.qd] = self.bounds(state, period.dt)
        return QpBlock(lower=lower, upper=upper)
