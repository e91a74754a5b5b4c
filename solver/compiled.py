"""The compiled period (core/, the extension solver._core): when the controller runs it, and the
arrays it exchanges with it.

The terms of solver/terms stay the reference and the extension point: core/terms mirrors each
of :data:`COMPILED_TERMS` (every built-in term), and the controller runs the compiled period only
while every other term it holds is switched off (its ``enabled`` parameter false), every value is
one the core knows and the period gives r(t) of every end effector or of none. The person reaches
the core as their figure's capsules and velocity; the core sweeps them for the damper and monitors
them itself, as ``Controller.scene`` and ``SpeedSeparation.monitor`` do.
``COBOT_BACKEND=python`` (or ``backend="python"``) keeps the Python path.

A whole offline run (solver/runner.py) runs in the core, periods, metrics and rows alike, when the
core covers its first period (:meth:`CompiledPeriod.covers_run`): nothing else changes between a
run's periods but the obstacles, which the core moves at their own velocity, and the person, whose
motion depends on time alone and reaches the core as an offset and a velocity per period.
"""

from __future__ import annotations

import os
import weakref
from typing import Any

import numpy as np

from solver.geometry import Obstacle, Pairs
from solver.kinematics import EndEffector, KinematicState
from solver.person import PARTS, Motion
from solver.robot import RobotModel
from solver.terms import (
    Gaze,
    Human,
    JointLimits,
    Manipulability,
    ObstacleAvoidance,
    Period,
    Relaxation,
    SingularityGuard,
    SpeedSeparation,
    Term,
    Tracking,
)
from solver.terms.ssm import Separation
from solver.trajectory import Trajectory

try:
    from solver import _core
except ImportError:  # a source tree where `pip install -e .` has not built the extension
    _core = None

BACKENDS = ("auto", "compiled", "python")
STATUSES = tuple(_core.STATUSES) if _core is not None else ()  # by the core's status codes
# The terms core/terms mirrors, in the order core/controller.cpp stacks them.
COMPILED_TERMS = (
    Tracking,
    JointLimits,
    ObstacleAvoidance,
    Relaxation,
    Manipulability,
    Gaze,
    SingularityGuard,
    SpeedSeparation,
)
SHAPES = {"sphere": 0.0, "capsule": 1.0, "box": 2.0}
PART_VALUES = 11  # a part's row: a, b, radius, velocity, spread (core/terms/term.hpp)
NO_OBSTACLES = np.zeros((0, 29))

_robots: weakref.WeakKeyDictionary[RobotModel, Any] = weakref.WeakKeyDictionary()


def available() -> bool:
    """Whether the extension is built and importable."""
    return _core is not None


def wanted(backend: str) -> bool:
    """Whether a controller constructed with ``backend`` runs the compiled period.

    ``auto``: when the extension is built and ``COBOT_BACKEND`` is not ``python``;
    ``compiled``: always (ImportError when the extension is not built); ``python``: never.

    Raises:
        ValueError: for another backend name.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "compiled" and _core is None:
        raise ImportError("the compiled core solver._core is not built (pip install -e .)")
    return backend == "compiled" or (
        backend == "auto" and _core is not None and os.environ.get("COBOT_BACKEND") != "python"
    )


def compiled_robot(robot: RobotModel):
    """The core's model of ``robot`` (built once per robot): the URDF, joints, frames, capsules, limits."""
    if robot not in _robots:
        ends = robot.capsule_ends_joint[:, :3]
        _robots[robot] = _core.Robot(
            urdf_path=str(robot.urdf_path),
            joints=robot.joint_names,
            ee_frames=robot.ee_frames,
            capsule_joints=robot.capsule_joints.astype(np.int32),
            capsule_a=ends[0::2],
            capsule_b=ends[1::2],
            capsule_radii=robot.capsule_radii,
            q_min=robot.q_min,
            q_max=robot.q_max,
            v_max=robot.v_max,
            a_max=robot.a_max,
            m_max=float(robot.m_max),
        )
    return _robots[robot]


def live_loop(robot: RobotModel, dt: float, spin: float):
    """The core's live loop (core/live_loop.hpp) for ``robot`` at period ``dt`` [s], spinning
    ``spin`` [s] before each deadline; not started."""
    return _core.LiveLoop(compiled_robot(robot), dt, spin)


def parts_of(human: Human) -> np.ndarray:
    """The person's figure as the core takes it (core/terms/term.hpp's Human::set_part): (P, 11)
    rows of each part's a, b, radius, velocity and spread, where they are now (velocity and
    spread 0 when not measured)."""
    capsules = human.figure().capsules()
    count = len(capsules)
    velocity = np.zeros((count, 3)) if capsules.velocity is None else capsules.velocity
    spread = np.zeros(count) if capsules.spread is None else capsules.spread
    return np.hstack((capsules.ends.reshape(-1, 6), capsules.radius[:, None], velocity, spread[:, None]))


def measured(human: Human | None) -> bool:
    """Whether the core takes the person's parts' velocities as measured."""
    return human is not None and human.figure().velocities is not None


def packed(obstacles: list[Obstacle]) -> np.ndarray:
    """The obstacles as the core takes them: one row of 29 numbers each (core/geometry.hpp)."""
    if not obstacles:
        return NO_OBSTACLES
    rows = np.empty((len(obstacles), 29))
    for row, o in zip(rows, obstacles):
        row[0], row[7] = SHAPES[o.shape], o.radius
        row[1:4], row[4:7], row[8:11], row[11:14], row[23:26], row[26:29] = (
            o.a,
            o.b,
            o.center,
            o.size,
            o.velocity,
            o.sweep,
        )
        row[14:23] = o.rotation.ravel()
    return rows


def compiled_trajectory(trajectory: Trajectory):
    """The core's copy of ``trajectory`` (core/trajectory.hpp): its segments' poses and durations."""
    segments = trajectory.segments
    return _core.Trajectory(
        start_rotations=np.vstack([s.start.rotation for s in segments]),
        start_translations=np.array([s.start.translation for s in segments]),
        goal_rotations=np.vstack([s.goal.rotation for s in segments]),
        goal_translations=np.array([s.goal.translation for s in segments]),
        durations=np.array([s.duration for s in segments]),
    )


class LiveRow:
    """The columns of a row of the compiled live loop, one per period (core/live_loop.hpp's LiveRow)."""

    sequence, legs, running, t, leg_time, status, time_scale, solve_time_us, stopped, latched = range(10)
    # m/m_max, gaze distance, view angle, min obstacle distance, deviation, separation, protective distance
    metrics = slice(10, 17)
    separation, protective, ssm_scale = 15, 16, 17
    p_ee = slice(18, 21)
    person_pair = slice(45, 51)  # the monitored closest pair's robot point, then person point
    protective_stop = slice(51, 54)  # in a protective stop, the time clear, the resume scale
    fixed = _core.LIVE_ROW_FIXED if _core is not None else 0  # then q (n), qd (n)

    @classmethod
    def q(cls, n: int) -> slice:
        return slice(cls.fixed, cls.fixed + n)

    @classmethod
    def qd(cls, n: int) -> slice:
        return slice(cls.fixed + n, cls.fixed + 2 * n)


class Inputs:
    """One controller's input array for the core's step and a view of each field in it
    (core/bindings.cpp, period_of): rewritten every period, never reallocated."""

    def __init__(self, size: int, robot: RobotModel):
        n, tasks = robot.nv, len(robot.ee_frames)
        self.array = np.zeros(size)
        self.q, self.previous_qd = self.array[:n], self.array[n : 2 * n]
        # t, dt, duration, task scale, stopped periods, latched, forced, secondary, person, references
        self.scalars = self.array[2 * n : 2 * n + 10]
        self.eye, self.gaze = self.array[2 * n + 10 : 2 * n + 13], self.array[2 * n + 13 : 2 * n + 16]
        start = 2 * n + 16
        self.targets = self._poses(start, tasks)
        self.references = self._poses(start + 12 * tasks, tasks)
        # the person: the monitor's previous scale, the protective stop (in it, time clear, resume
        # scale), velocities measured, part count, uncertainty; each part's 11 values
        # (core/bindings.cpp, read_person)
        start += 24 * tasks
        self.person = self.array[start : start + 7]
        self.parts = self.array[start + 7 : start + 7 + PART_VALUES * len(PARTS)].reshape(len(PARTS), PART_VALUES)
        assert start + 7 + PART_VALUES * len(PARTS) == size, "the core lays its inputs out otherwise"

    def _poses(self, start: int, tasks: int) -> tuple[np.ndarray, np.ndarray]:
        positions = self.array[start : start + 3 * tasks].reshape(tasks, 3)
        return positions, self.array[start + 3 * tasks : start + 12 * tasks].reshape(tasks, 3, 3)

    def fill(self, controller, q, period: Period) -> None:
        self.q[:] = q
        self.previous_qd[:] = controller.previous_qd
        human = period.human
        self.scalars[:] = (
            period.t,
            period.dt,
            period.duration,
            period.task_scale,
            controller.stopped_periods,
            controller.latched,
            period.force_relaxation,
            period.secondary,
            human is not None,
            bool(period.references),
        )
        self.person[:4] = (
            controller.previous_ssm_scale,
            controller.protective,
            controller.clear_time,
            controller.resume_scale,
        )
        if human is not None:
            self.eye[:], self.gaze[:] = human.eye, human.gaze
            parts = parts_of(human)
            self.parts[: len(parts)] = parts
            self.person[4:] = measured(human), len(parts), human.uncertainty
        for (positions, rotations), poses in (
            (self.targets, (period.target, *period.other_targets)),
            (self.references, period.references),
        ):
            for k, pose in enumerate(poses):
                positions[k], rotations[k] = pose.translation, pose.rotation


class Outputs:
    """Where the core's step writes each output in its one array (core/bindings.cpp, write_outputs)."""

    def __init__(self, robot: RobotModel):
        n, tasks, bodies = robot.nv, len(robot.ee_frames), len(robot.capsules)
        self.shapes = {
            "qd": (n,),
            "scale": (),
            "m": (),
            "positions": (tasks, 3),
            "rotations": (3 * tasks, 3),
            "J": (6 * tasks, n),
            "J_world": (6, n),
            "ends": (bodies, 2, 3),
            "gaze": (4,),
            "ssm_scale": (),
            "protective": (3,),
        }
        self.slices, start = {}, 0
        for name, shape in self.shapes.items():
            size = int(np.prod(shape))
            self.slices[name] = slice(start, start + size)
            start += size
        self.pairs = start  # then 12 numbers per pair, then 14 + n per monitored pair

    def views(self, out: np.ndarray) -> dict[str, Any]:
        return {name: out[self.slices[name]].reshape(shape) for name, shape in self.shapes.items()}


class CompiledState(KinematicState):
    """The kinematics the compiled period computed, with :class:`KinematicState`'s attributes."""

    def __init__(self, robot: RobotModel, q: np.ndarray, views: dict[str, Any]):
        self.robot = robot
        self.q = q
        positions, rotations, J = views["positions"], views["rotations"], views["J"]
        self.end_effectors = [
            EndEffector(positions[k], rotations[3 * k : 3 * k + 3], J[6 * k : 6 * k + 6]) for k in range(len(positions))
        ]
        first = self.end_effectors[0]
        self.p_ee, self.R_ee, self.J = first.p, first.R, first.J
        self._J_world = views["J_world"]
        self.capsule_ends = views["ends"]
        self.capsule_a, self.capsule_b = self.capsule_ends[:, 0], self.capsule_ends[:, 1]
        self._m = float(views["m"])

    @property
    def m(self) -> float:
        return self._m


def _pairs(rows: np.ndarray) -> Pairs:
    """Pairs from the core's 12 numbers per pair: body, obstacle, distance, p_robot, p_obstacle, normal."""
    index = rows[:, :2].astype(np.intp)
    return Pairs(index[:, 0], index[:, 1], rows[:, 2], rows[:, 3:6], rows[:, 6:9], rows[:, 9:12])


class CompiledPeriod:
    """The core's controller for one :class:`solver.controller.Controller`.

    The controller's parameters reach the core when a term's values are replaced (as
    ``Term.configure`` and ``Controller.configure`` do; they are never changed in place); its
    previous command, speed and separation monitoring's previous scale, stopped-period count and
    latch go in and come back every period.
    ``covers`` is asked first, every period.
    """

    def __init__(self, robot: RobotModel):
        self.robot = robot
        self.core = _core.Controller(compiled_robot(robot))
        self.inputs = Inputs(self.core.input_size(), robot)
        self.outputs = Outputs(robot)
        self._pushed: dict[str, dict] = {}

    def covers(self, terms: dict[str, Term], period: Period) -> bool:
        """Whether the core can run this period: the terms of :data:`COMPILED_TERMS` come in that
        order with values the core knows, every other term is switched off, and the period gives
        r(t) of every end effector or of none."""
        mirrored = []
        for term in terms.values():
            if type(term) in COMPILED_TERMS:
                mirrored.append(type(term))
            elif term.values.get("enabled") is not False:
                return False
        return (
            tuple(mirrored) == COMPILED_TERMS
            and len(period.references) in (0, period.tasks)
            and self._configured(terms)
        )

    def covers_run(self, terms: dict[str, Term], first: Period) -> bool:
        """Whether the core can run a whole offline run whose first period is ``first``: it covers
        that period (the terms and the references do not change between a run's periods)."""
        return self.covers(terms, first)

    def covers_live(self, terms: dict[str, Term], period: Period) -> bool:
        """Whether the compiled live loop (core/live_loop.hpp) can run periods like ``period``: the
        core covers it (the loop gets the person as the period does: parts and velocity)."""
        return self.covers(terms, period)

    def run(
        self, controller, q, trajectories: list[Trajectory], steps: int, first: Period, motion: Motion | None
    ) -> dict[str, Any]:
        """A whole offline run from rest at ``q`` (core/run.hpp): ``steps`` periods following
        ``trajectories`` (one per end effector) among ``first``'s obstacles and person, the person
        moved by ``motion`` (None: still, their velocity not measured) as offline_person.human_of moves
        them; the result's rows as arrays (t, q, qd, ee_position, …, solve_time_us; status a
        list), the metrics of solver/runner.py's measure. ``covers_run`` is asked first."""
        human = first.human
        times = [k * first.dt for k in range(steps + 1)]
        still = np.zeros((steps + 1, 3))
        return self.core.run(
            trajectories=[compiled_trajectory(t) for t in trajectories],
            q0=np.asarray(q, float),
            dt=first.dt,
            steps=steps,
            obstacles=packed(first.obstacles),
            has_human=human is not None,
            eye=np.zeros(3) if human is None else human.eye,
            gaze=np.ones(3) if human is None else human.gaze,
            parts=np.zeros((0, PART_VALUES)) if human is None else parts_of(human),
            measured=motion is not None,
            offsets=still if motion is None else np.array([motion.offset(t) for t in times]),
            velocities=still if motion is None else np.array([motion.velocity(t) for t in times]),
        )

    def _configured(self, terms: dict[str, Term]) -> bool:
        """Pushes the values replaced since the last period; False while one is a parameter or a
        choice the core does not know (added to a term in Python only): the period runs in Python."""
        changed = {
            section: term.values
            for section, term in terms.items()
            if type(term) in COMPILED_TERMS and self._pushed.get(section) is not term.values
        }
        if changed:
            try:
                self.core.configure(changed)
            except ValueError:
                return False
            self._pushed.update(changed)
        return True

    def _fill(self, controller, q, period: Period) -> np.ndarray:
        """The period's inputs written into :attr:`inputs` (the person among them); the given obstacles packed."""
        self.inputs.fill(controller, q, period)
        return packed(period.obstacles)

    def step(self, controller, q, period: Period) -> tuple[np.ndarray, str, KinematicState, dict, float]:
        """One period as ``controller.step`` computes it: (qd, status, state, info, time scale).

        Updates the controller's previous command, monitor scale, stopped-period count and latch.
        """
        obstacles = self._fill(controller, q, period)
        parts = int(self.inputs.person[5]) if period.human is not None else 0
        bodies, n = len(self.robot.capsules), self.robot.nv
        out = np.empty(self.outputs.pairs + 12 * bodies * (len(obstacles) + parts) + (14 + n) * bodies * parts)
        status, stopped, latched, pairs, gaze, clipped, monitored = self.core.step(self.inputs.array, obstacles, out)
        views = self.outputs.views(out)
        qd = views["qd"]
        controller.previous_qd, controller.stopped_periods, controller.latched = qd, stopped, latched
        controller.previous_ssm_scale = float(views["ssm_scale"])
        protective, clear_time, resume_scale = views["protective"]
        controller.protective, controller.clear_time = bool(protective), float(clear_time)
        controller.resume_scale = float(resume_scale)
        info: dict[str, Any] = {}
        start = self.outputs.pairs
        if pairs >= 0:
            info["pairs"] = _pairs(out[start : start + 12 * pairs].reshape(pairs, 12))
            start += 12 * pairs
        if monitored >= 0:
            rows = out[start : start + (14 + n) * monitored].reshape(monitored, 14 + n)
            watch = _pairs(rows[:, :12])
            closest = int(np.argmin(watch.distance))
            estimated = period.human.uncertainty
            info["separation"] = Separation(watch, rows[:, 12], rows[:, 13], rows[:, 14:], closest, estimated)
        if gaze:
            info["gaze_point"], info["gaze_distance"] = views["gaze"][:3], float(views["gaze"][3])
        if clipped >= 0:
            info["hessian_clipped"] = clipped
        state = CompiledState(self.robot, np.array(q, float), views)
        return qd, status, state, info, float(views["scale"])

    def assemble(self, controller, q, period: Period, rung: int = 0) -> dict[str, np.ndarray] | None:
        """For tests: the QP of fallback rung ``rung`` (0: the period itself) as the core stacks it,
        or None when a term cannot form its block."""
        assert self.covers(controller.terms, period), "a period the core does not run"
        obstacles = self._fill(controller, q, period)
        return self.core.assemble(self.inputs.array, obstacles, rung)

    def inject_fault(self, kind: str, value: float = 0.0, calls: int = -1) -> None:
        """For tests: the next ``calls`` solves (all while negative) fail (``fail``) or return
        ``value`` everywhere (``value``); ``none`` solves again."""
        self.core.inject_fault(kind, value, calls)
