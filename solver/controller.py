"""One control period: kinematics → terms → QP → a safe command (docs/method.md §12)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from solver import compiled
from solver.errors import ModelError, ScenarioError
from solver.geometry import segment_pairs
from solver.kinematics import KinematicState
from solver.qp import Layout, QpProblem, QpSolver
from solver.robot import RobotModel
from solver.terms import TERM_CLASSES, JointLimits, Period, Term

# The fallback ladder (docs/method.md §12): each rung changes the period and solves
# again. Relaxation forced on, then the secondary objectives dropped, then the task scaled
# down, then a QP that only brakes (task 0) while it keeps every constraint. When even that
# fails, the command decelerates to rest within the acceleration limit ("stopped").
FALLBACKS = (
    ("ok", {}),
    ("relaxed", {"force_relaxation": True}),
    ("tracking_only", {"force_relaxation": True, "secondary": False}),
    ("task_scaled", {"force_relaxation": True, "secondary": False, "task_scale": 0.25}),
    ("stopped", {"force_relaxation": True, "secondary": False, "task_scale": 0.0}),
)
FEASIBILITY_TOLERANCE = 1e-6  # largest constraint violation accepted from the solver
FALLBACK_STATUSES = frozenset(name for name, _ in FALLBACKS[1:]) | {"fault_latched"}
LATCH_PERIODS = 50  # consecutive "stopped" periods after which the fault latches until reset()
# The protective stop (docs/method.md §10.1): the person, not the controller, stops the robot.
# It holds until the person has been clear by this margin [m] for this long [s]; then the task
# comes back over RESUME_TIME [s], as speed and separation monitoring's scale does.
CLEAR_MARGIN = 0.05
CLEAR_DWELL = 0.5
RESUME_TIME = 0.5
HOLD = {"secondary": False, "task_scale": 0.0}  # the protective stop's QP: the hand held where it is


@dataclass
class Command:
    """The outcome of one period.

    Attributes:
        qd: joint velocities to apply for one period [rad/s]; finite, inside the box.
        status: ``ok``, ``ssm_slowdown`` (speed and separation monitoring is slowing the task),
            ``protective_stop`` (the person stops the robot, docs/method.md §10.1),
            ``singularity_slowdown`` / ``singularity_stop`` (the guard is), or the fallback that
            ran (``relaxed``, ``tracking_only``, ``task_scaled``, ``stopped``, ``fault_latched``).
        solve_time_us: the whole period [µs].
        state: the kinematics at the period's start.
        info: what the terms measured (``pairs``, ``gaze_point``, ``separation``, ``hessian_clipped``, …).
        time_scale: how fast the caller should advance the trajectory next: the singularity
            guard's s times speed and separation monitoring's, ∈ [0, 1].
    """

    qd: np.ndarray
    status: str
    solve_time_us: float
    state: KinematicState
    info: dict[str, Any] = field(default_factory=dict)
    time_scale: float = 1.0


def _person_in_qp(period: Period, alone: Period, info: dict) -> bool:
    """Whether the person shapes ``period``'s QP, as ``info`` (its blocks' info) shows: monitoring
    runs, or the damper has a row for one of their body parts (the obstacles after ``alone``'s)."""
    pairs = info.get("pairs")
    return period.separation is not None or (pairs is not None and bool((pairs.obstacle >= len(alone.obstacles)).any()))


class Controller:
    """The QP-based IK controller with every term of the method.

    Args:
        robot: the robot model.
        dt: control period T [s].
        values: parameter values by section (``""`` for top-level keys such as q_weight).
        backend: ``auto`` runs the compiled period (core/, solver/compiled.py) when it is built and
            ``COBOT_BACKEND`` is not ``python``; ``compiled`` or ``python`` choose. Either way a
            period runs in Python while a term without a compiled counterpart is switched on.
    """

    def __init__(
        self, robot: RobotModel, dt: float = 0.01, values: dict[str, dict] | None = None, backend: str = "auto"
    ):
        self.robot = robot
        self.dt = dt
        self.terms: dict[str, Term] = {cls.section: cls() for cls in TERM_CLASSES}
        self.solver = QpSolver()
        self.compiled = compiled.CompiledPeriod(robot) if compiled.wanted(backend) else None
        self.configure(values or {})
        self.reset()

    def reset(self) -> None:
        """Forgets the previous command and clears a latched fault (a new start)."""
        self.previous_qd = np.zeros(self.robot.nv)
        self.previous_ssm_scale = 1.0
        self.stopped_periods = 0
        self.latched = False
        self.protective = False  # in a protective stop
        self.clear_time = 0.0  # [s] the person has been clear for, in a protective stop
        self.resume_scale = 1.0  # the task's scale coming back after a protective stop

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

    def scene(self, period: Period) -> Period:
        """``period`` with the person among its obstacles: their body (or the head sphere) swept
        over the prediction horizon ``ssm.reaction_time`` and moving at their measured velocity,
        for the distance damper (docs/method.md §4, §9)."""
        if period.human is None:
            return period
        horizon = self.terms["ssm"].values["reaction_time"]
        return replace(period, obstacles=[*period.obstacles, *period.human.figure().obstacles(horizon)])

    def step(self, q: np.ndarray, period: Period) -> Command:
        """Computes the command for one period from configuration ``q`` [rad].

        Never raises on numerical trouble and never returns a non-finite command.

        Raises:
            ModelError: when ``period`` has not one target per end effector of the robot.
        """
        if period.tasks != len(self.robot.ee_frames):
            raise ModelError(
                f"{period.tasks} targets for the {len(self.robot.ee_frames)} end effectors of {self.robot.name}"
            )
        start = time.perf_counter()
        if self.compiled is not None and self.compiled.covers(self.terms, period):
            qd, status, state, info, scale = self.compiled.step(self, q, period)
            return Command(qd, status, (time.perf_counter() - start) * 1e6, state, info, scale)
        given = period.obstacles
        period = self.scene(period)
        state = KinematicState(self.robot, q)
        if period.q_weight != self.terms[""].values["q_weight"]:
            period = replace(period, q_weight=self.terms[""].values["q_weight"])
        lower, upper = self.joint_limits.bounds(state, period.dt, self.previous_qd)
        unknown = ~(np.isfinite(lower) & np.isfinite(upper))
        if unknown.any():  # a joint without a reading (sensor fault) brakes as fast as it may
            step = self.robot.a_max * period.dt
            brake = np.clip(0.0, np.nan_to_num(self.previous_qd) - step, np.nan_to_num(self.previous_qd) + step)
            lower, upper = np.where(unknown, brake, lower), np.where(unknown, brake, upper)
        # The singularity guard slows the trajectory (the caller's clock) and the task itself,
        # so that a hand lagging behind its reference does not keep pulling into the singularity.
        scale = self.terms["singularity"].time_scale(state) if np.isfinite(state.m) else 0.0
        period = replace(
            period, qd_lower=lower, qd_upper=upper, qd_previous=self.previous_qd, task_scale=period.task_scale * scale
        )
        # Speed and separation monitoring slows the task and the clock the same way, from what the
        # task asks of the arm near the person; its rows keep each pair's approach within v_max.
        monitor = self.terms["ssm"]
        watch = monitor.monitor(state, period)
        ssm_scale = 1.0 if watch is None else monitor.time_scale(watch, state, period, self.previous_ssm_scale)
        self.previous_ssm_scale = ssm_scale
        self._watch_protective(state, period, watch)
        alone = replace(period, obstacles=given)  # the period as it would be without the person
        period = replace(period, task_scale=period.task_scale * ssm_scale * self.resume_scale, separation=watch)
        if self.latched:
            status, qd, info = "fault_latched", np.zeros(self.robot.nv), {}
        elif self.protective:
            status, qd, info = self._hold(state, period)
        else:
            status, qd, info = self._fallback_ladder(state, period, alone)
        # Solver tolerances are not limits; braking to rest is "0 clipped to the box".
        qd = np.minimum(np.maximum(qd, lower), upper)
        self.stopped_periods = self.stopped_periods + 1 if status == "stopped" else 0
        self.latched = self.latched or self.stopped_periods >= LATCH_PERIODS
        if status == "protective_stop":
            scale = 0.0  # the trajectory's clock stops where it is
        elif status == "ok" and ssm_scale * self.resume_scale < 1.0:
            status = "ssm_slowdown"
        elif status == "ok" and scale < 1.0:
            status = "singularity_stop" if scale == 0.0 else "singularity_slowdown"
        self.previous_qd = qd
        time_scale = scale * ssm_scale * self.resume_scale
        return Command(qd, status, (time.perf_counter() - start) * 1e6, state, info, time_scale)

    def _watch_protective(self, state: KinematicState, period: Period, watch) -> None:
        """Enters the protective stop while the person is inside the keep-out distance (some pair
        with d ≤ S_p at rest), leaves it once they have been clear by CLEAR_MARGIN for CLEAR_DWELL,
        and brings the task back over RESUME_TIME after (docs/method.md §10.1). Without monitoring
        the keep-out distance is the damper's security distance d_s."""
        if period.human is None or not np.isfinite(state.capsule_ends).all():
            clearance = np.inf
        elif watch is not None:
            clearance = float(np.min(watch.keep_out(self.terms["ssm"].values)))
        else:
            parts = period.human.figure().capsules()
            pairs = segment_pairs(state.capsule_ends, self.robot.capsule_radii, parts.ends, parts.radius)
            clearance = float(pairs.distance.min()) - self.terms["collision"].values["d_s"]
        if clearance <= 0.0:
            self.protective, self.clear_time = True, 0.0
        elif self.protective:
            self.clear_time = self.clear_time + period.dt if clearance >= CLEAR_MARGIN else 0.0
            self.protective = self.clear_time < CLEAR_DWELL - 1e-9
        if self.protective:
            self.resume_scale = 0.0
        else:
            self.resume_scale = min(self.resume_scale + period.dt / RESUME_TIME, 1.0)

    def _hold(self, state: KinematicState, period: Period) -> tuple[str, np.ndarray, dict]:
        """The protective stop's period: the QP that holds the hand where it is (the task 0, strict)
        and keeps every constraint, so the arm gives way to the person within its limits where its
        redundancy can, else qd = 0 (clipped to the box by the caller: the fastest braking
        allowed). The hand never leaves the path to flee: the trajectory resumes from it."""
        qd, info = self._solve(state, replace(period, **HOLD))
        return "protective_stop", np.zeros(self.robot.nv) if qd is None else qd, info

    def _fallback_ladder(self, state: KinematicState, period: Period, alone: Period) -> tuple[str, np.ndarray, dict]:
        """Solves each rung of FALLBACKS in turn; qd = 0 (``stopped``, clipped to the box by
        the caller: the fastest braking allowed) when every rung fails. When the period fails only
        because of the person (``alone``, the period without their body among the obstacles,
        without monitoring's rows and scale, solves), the person stops the robot: the protective
        stop, not a fallback (docs/method.md §10.1); a person who shapes none of the QP's rows
        cannot have made it fail, and the ladder goes on."""
        info: dict[str, Any] = {}
        for status, changes in FALLBACKS:
            if "task_scale" in changes:  # the rungs scale the task further down
                changes = {**changes, "task_scale": changes["task_scale"] * period.task_scale}
            qd, info = self._solve(state, replace(period, **changes) if changes else period)
            if qd is not None:
                return status, qd, info
            if not changes and period.human is not None and _person_in_qp(period, alone, info):
                if self._solve(state, alone)[0] is not None:
                    self.protective, self.clear_time, self.resume_scale = True, 0.0, 0.0
                    return self._hold(state, period)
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
            if not problem.finite():
                return None, info
            z = self.solver.solve(problem)
        except (ValueError, np.linalg.LinAlgError, RuntimeError):
            return None, info
        if z is None or not np.isfinite(z).all() or problem.violation(z) > FEASIBILITY_TOLERANCE:
            return None, info
        return z[layout.qd], info
