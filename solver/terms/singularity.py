"""The singularity guard: slow the task down before the Jacobian loses rank (docs/method.md §11).

Not a QP term: it scales the pace at which the caller advances along the trajectory, from 1
at ``m_slow`` down to 0 at ``m_stop`` (normalised manipulability m/m_max), with the quintic
of docs/method.md §5 so the slowdown is smooth. The manipulability term (§6) and the arm's
self-motion can then lift the index again, and the task resumes.
"""

from __future__ import annotations

from solver.errors import ScenarioError
from solver.kinematics import KinematicState
from solver.params import Parameter
from solver.qp import Layout
from solver.terms.base import Period, Term
from solver.terms.relaxation import quintic


class SingularityGuard(Term):
    """Time scaling s(m/m_max) ∈ [0, 1] of the trajectory near a singularity."""

    section = "singularity"
    doc = "Slow the task down smoothly as the arm nears a singularity, and stop it before the Jacobian loses rank."
    parameters = [
        Parameter("enabled", True, "whether the guard slows the task near a singularity"),
        Parameter("m_slow", 0.05, "normalised manipulability below which the task slows down", 0.0, 1.0),
        Parameter("m_stop", 0.01, "normalised manipulability at which the task stops", 0.0, 1.0),
    ]

    def check(self, values):
        if values["m_stop"] >= values["m_slow"]:
            raise ScenarioError(
                "singularity.m_stop",
                f"must be below singularity.m_slow (got m_stop={values['m_stop']}, m_slow={values['m_slow']})",
            )

    def time_scale(self, state: KinematicState) -> float:
        """How fast the caller should advance the trajectory this period (1: full speed)."""
        v = self.values
        if not v["enabled"]:
            return 1.0
        return quintic((state.m / state.robot.m_max - v["m_stop"]) / (v["m_slow"] - v["m_stop"]))

    def block(self, state: KinematicState, period: Period, layout: Layout) -> None:
        return None
