"""One control period: kinematics → terms → QP → a safe command (FORMULATION §8)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from solver.errors import ScenarioError
from solver.kinematics import KinematicState
from solver.qp import Layout, QpProblem, QpSolver
from solver.robot import RobotModel
from solver.terms import TERM_CLASSES, JointLimits, Period, Term

# Each rung changes the period, then solves again (FORMULATION §8); "stopped" commands qd = 0.
FALLBACKS = (
    ("ok", {}),
    ("relaxed", {"force_relaxation": True}),
    ("tracking_only", {"force_relaxation": True, "secondary": False}),
)
FEASIBILITY_TOLERANCE = 1e-6  # largest constraint violation accepted from the solver


@dataclass
class Command:
    """The outcome of one period.

    Attributes:
        qd: joint velocities to apply for one period [rad/s]; finite, inside the box.
        status: ``ok`` or the fallback that ran (``relaxed``, ``tracking_only``, ``stopped``).
        solve_time_us: the whole period [µs].
        state: the kinematics at the period's start.
        info: what the terms measured (``pairs``, ``gaze_point``, ``hessian_clipped``, …).
    """

    qd: np.ndarray
    status: str
    solve_time_us: float
    state: KinematicState
    info: dict[str, Any] = field(default_factory=dict)


class Controller:
    """The QP-based IK controller with every term of the method.

    Args:
        robot: the robot model.
        dt: control period T [s].
        values: parameter values by section (``""`` for top-level keys such as q_weight).
    """

    def __init__(self, robot: RobotModel, dt: float = 0.01, values: dict[str, dict] | None = None):
        self.robot = robot
        self.dt = dt
        self.terms: dict[str, Term] = {cls.section: cls() for cls in TERM_CLASSES}
        self.solver = QpSolver()
        self.configure(values or {})

    @property
    def joint_limits(self) -> JointLimits:
        return self.terms["joint_limits"]

    def configure(self, updates: dict[str, dict]) -> None:
        """Applies parameter updates by section, all or nothing.

        Raises:
            ScenarioError: naming the first bad field; nothing is changed then.
        """
        checked = {}
        for section, section_updates in updates.items():
            term = self.terms.get(section)
            if term is None:
                raise ScenarioError(section, f"unknown section; known: {', '.join(s for s in self.terms if s)}")
            checked[section] = term.validated(section_updates)
        for section, values in checked.items():
            self.terms[section].settings.values = values

    def parameters(self) -> dict[str, dict]:
        """The current parameter values by section."""
        return {section: dict(term.values) for section, term in self.terms.items()}

    def step(self, q: np.ndarray, period: Period) -> Command:
        """Computes the command for one period from configuration ``q`` [rad].

        Never raises on numerical trouble and never returns a non-finite command.
        """
        start = time.perf_counter()
        state = KinematicState(self.robot, q)
        period = replace(period, q_weight=self.terms[""].values["q_weight"])
        # A non-finite joint (a sensor fault) gets the box [0, 0].
        lower, upper = (np.nan_to_num(x, nan=0.0) for x in self.joint_limits.bounds(state, period.dt))
        status, qd, info = self._fallback_ladder(state, period)
        qd = np.clip(qd, lower, upper)  # solver tolerances are not limits
        return Command(qd, status, (time.perf_counter() - start) * 1e6, state, info)

    def _fallback_ladder(self, state: KinematicState, period: Period) -> tuple[str, np.ndarray, dict]:
        """Solves each rung of FALLBACKS in turn; qd = 0 (``stopped``) when every rung fails."""
        info: dict[str, Any] = {}
        for status, changes in FALLBACKS:
            qd, info = self._solve(state, replace(period, **changes))
            if qd is not None:
                return status, qd, info
        return "stopped", np.zeros(self.robot.nv), info

    def _solve(self, state: KinematicState, period: Period) -> tuple[np.ndarray | None, dict]:
        """Builds and solves one QP; returns (qd or None, the terms' info)."""
        layout = Layout(self.robot.nv)
        terms = list(self.terms.values())
        for term in terms:
            term.reserve(period, layout)
        info: dict[str, Any] = {}
        try:
            blocks = [b for b in (term.block(state, period, layout) for term in terms) if b is not None]
            for block in blocks:
                info.update(block.info)
            problem = QpProblem.stack(layout, blocks)
            if not all(
                np.all(np.isfinite(x)) for x in (problem.H, problem.g, problem.A, problem.b, problem.C, problem.u)
            ):
                return None, info
            z = self.solver.solve(problem)
        except (ValueError, np.linalg.LinAlgError, RuntimeError):
            return None, info
        if z is None or not np.all(np.isfinite(z)) or problem.violation(z) > FEASIBILITY_TOLERANCE:
            return None, info
        return z[layout.qd], info
