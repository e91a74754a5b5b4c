"""The compiled period (core/, the extension solver._core): when the controller runs it, and the
arrays and parameters it exchanges with it.

The terms of solver/terms stay the reference and the extension point: core/terms mirrors each
built-in term (solver.terms.TERM_CLASSES, the sections of ``_core.SECTIONS``), and the controller
runs the compiled period only while every other term it holds is switched off (its ``enabled``
parameter false), every value is one the core knows and the period gives r(t) of every end
effector or of none. The person reaches the core as their figure's capsules and velocity; the
core sweeps them for the damper and monitors them itself, as ``Controller.scene`` and
``SpeedSeparation.monitor`` do. Every array crossing the boundary is found by the field names of
core/layout.hpp (:class:`Layout`); the parameters by the names of the terms' declarations.
``COBOT_BACKEND=python`` (or ``backend="python"``) keeps the Python path.

A whole offline run (solver/runner.py) runs in the core, periods, metrics and rows alike, when the
core covers its first period (:meth:`CompiledPeriod.covers_run`): nothing else changes between a
run's periods but the obstacles, which the core moves at their own velocity, and the person, whose
motion depends on time alone and reaches the core as an offset and a velocity per period. On the
MuJoCo plant the core steps the model and data solver/plant.py built (:func:`compiled_plant`).
"""

from __future__ import annotations

import math
import os
import weakref
from typing import Any

import numpy as np

from solver.errors import PlantError
from solver.geometry import Obstacle, Pairs
from solver.kinematics import EndEffector, KinematicState
from solver.person import Motion
from solver.plant import MujocoPlant
from solver.robot import RobotModel
from solver.terms import (
    TERM_CLASSES,
    Human,
    Period,
    Term,
)
from solver.terms.ssm import Separation
from solver.trajectory import Trajectory

try:
    from solver import _core
except ImportError:  # a source tree where `pip install -e .` has not built the extension
    _core = None

BACKENDS = ("auto", "compiled", "python")
STATUSES = tuple(_core.STATUSES) if _core is not None else ()  # by the core's status codes


class Layout:
    """An array the core exchanges, its fields found by name as core/layout.hpp declares them:
    ``layout.index(name)`` (an index, or a slice of the flattened field) and ``layout.view(array, name)``."""

    def __init__(self, fields: dict[str, tuple[int, tuple[int, ...]]]):
        self.fields = fields
        self.size = max((offset + math.prod(shape) for offset, shape in fields.values()), default=0)

    def index(self, name: str) -> int | slice:
        offset, shape = self.fields[name]
        return offset if shape == () else slice(offset, offset + math.prod(shape))

    def view(self, array: np.ndarray, name: str) -> np.ndarray:
        offset, shape = self.fields[name]
        return array[offset : offset + math.prod(shape)].reshape(shape)

    def indices(self, names: tuple[str, ...]) -> np.ndarray:
        """The offsets of the one-number fields ``names``, to read or write them in one step."""
        return np.array([self.index(name) for name in names])


if _core is not None:
    OBSTACLE, PART, PAIR = Layout(_core.obstacle_fields()), Layout(_core.part_fields()), Layout(_core.pair_fields())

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


def plant_available() -> bool:
    """Whether the core can step the MuJoCo plant: built, against the MuJoCo it runs with (the
    plant reads MuJoCo's structs, whose layout is the headers' of the build)."""
    if _core is None:
        return False
    import mujoco

    return _core.MUJOCO_VERSION == mujoco.mj_version()


def compiled_plant(plant: MujocoPlant, reads: int | None = None):
    """The core's plant (core/plant/mujoco_plant.hpp) stepping a copy of ``plant``'s model and
    data from where they are, with ``plant``'s servos, latency and estimate. The encoders' noise
    of ``reads`` readings is drawn now from ``plant``'s generator, as ``plant.read`` draws it (an
    offline run's, which the reference's equals); with ``reads`` None (a live session's) the core
    draws it itself, and places every obstacle where the live scene has it each period."""
    nv = plant.robot.nv
    given = reads or 0
    noise = plant.rng.normal(0.0, plant.noise, (given, nv)) if plant.noise > 0 else np.zeros((given, nv))
    live = reads is None
    return _core.MujocoPlant(
        model=plant.model,
        data=plant.data,
        q0=plant.q_command,
        dt=plant.dt,
        substeps=plant.substeps,
        latency_steps=plant.latency_steps,
        gain=plant.gain,
        noise=noise,
        noise_sigma=plant.noise if live else 0.0,
        seed=int(plant.rng.integers(2**63)) if live else 0,
        robot_geoms=np.flatnonzero(plant.is_robot).tolist(),
        moving_mocap=[int(mocap) for mocap, _ in plant.moving],
        moving_center=np.array([o.center for _, o in plant.moving]).reshape(-1, 3),
        moving_velocity=np.array([o.velocity for _, o in plant.moving]).reshape(-1, 3),
        part_mocap=[int(mocap) for mocap in plant.part_bodies],
        obstacle_mocap=[int(mocap) for mocap in plant.obstacle_bodies.values()] if live else [],
    )


def live_loop(robot: RobotModel, dt: float, spin: float):
    """The core's live loop (core/live_loop.hpp) for ``robot`` at period ``dt`` [s], spinning
    ``spin`` [s] before each deadline; not started."""
    return _core.LiveLoop(compiled_robot(robot), dt, spin)


def gradient_times(robot: RobotModel, configurations: np.ndarray) -> tuple[float, float]:
    """Medians [µs], timed in the core, of the exact ∇m from a period's kinematics and of the
    numeric one at each of ``configurations`` (K, n) (docs/method.md §6; the bench's row)."""
    return _core.gradient_times(compiled_robot(robot), np.asarray(configurations, dtype=float))


def parts_of(human: Human | None) -> np.ndarray:
    """The person's figure as the core takes it (Human::set_parts): a row of :data:`PART` per part
    (its ends, radius, velocity and spread) where they are now (velocity and spread 0 when not
    measured); no rows without a person."""
    if human is None:
        return np.zeros((0, PART.size))
    capsules = human.figure().capsules()
    rows = np.zeros((len(capsules), PART.size))
    rows[:, PART.index("a")], rows[:, PART.index("b")] = capsules.ends[:, 0], capsules.ends[:, 1]
    rows[:, PART.index("radius")] = capsules.radius
    if capsules.velocity is not None:
        rows[:, PART.index("velocity")] = capsules.velocity
    if capsules.spread is not None:
        rows[:, PART.index("spread")] = capsules.spread
    return rows


def measured(human: Human | None) -> bool:
    """Whether the core takes the person's parts' velocities as measured."""
    return human is not None and human.figure().velocities is not None


def packed(obstacles: list[Obstacle]) -> np.ndarray:
    """The obstacles as the core takes them: a row of :data:`OBSTACLE` each, its fields the
    obstacle's attributes of the same names (the shape by its code)."""
    rows = np.zeros((len(obstacles), OBSTACLE.size))
    for row, o in zip(rows, obstacles):
        for name in OBSTACLE.fields:
            value = _core.SHAPES[o.shape] if name == "shape" else getattr(o, name)
            row[OBSTACLE.index(name)] = value if np.ndim(value) == 0 else np.ravel(value)
    return rows


def core_parameters(terms: dict[str, Term]):
    """The core's parameters (``_core.Parameters``) from the values of ``terms``' built-in terms,
    which declare every parameter; the core's fields carry the same names.

    Raises:
        ValueError: a value the core does not take (a parameter or a choice added in Python
            only), named ``section.key``.
    """
    parameters = _core.Parameters()
    for section, attribute in _core.SECTIONS.items():
        fields = getattr(parameters, attribute)
        for key, value in terms[section].values.items():
            try:
                setattr(fields, key, value)
            except (AttributeError, TypeError, ValueError) as error:
                field = f"{section}.{key}" if section else key
                raise ValueError(f"{field}: not a value of the compiled core") from error
    return parameters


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


def live_row(live) -> Layout:
    """The columns of the rows ``live`` (the core's LiveLoop) gives, one row per period."""
    return Layout(live.row_fields())


class Inputs:
    """One controller's input array for the core's step, a view of each of its fields by name
    (core/layout.hpp's StepInputs): rewritten every period, never reallocated."""

    SCALARS = (
        "t",
        "dt",
        "duration",
        "task_scale",
        "stopped_periods",
        "latched",
        "force_relaxation",
        "secondary",
        "has_human",
        "has_references",
        "previous_ssm_scale",
        "protective",
        "clear_time",
        "resume_scale",
    )
    PERSON = ("measured", "part_count", "uncertainty")

    def __init__(self, layout: Layout):
        self.array = np.zeros(layout.size)
        view = lambda name: layout.view(self.array, name)  # noqa: E731
        self.q, self.previous_qd, self.eye, self.gaze = view("q"), view("previous_qd"), view("eye"), view("gaze")
        self.targets = view("target_positions"), view("target_rotations")
        self.references = view("reference_positions"), view("reference_rotations")
        self.parts = view("parts")
        self.scalars, self.person = layout.indices(self.SCALARS), layout.indices(self.PERSON)

    def fill(self, controller, q, period: Period) -> None:
        self.q[:] = q
        self.previous_qd[:] = controller.previous_qd
        human = period.human
        self.array[self.scalars] = (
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
            controller.previous_ssm_scale,
            controller.protective,
            controller.clear_time,
            controller.resume_scale,
        )
        if human is not None:
            self.eye[:], self.gaze[:] = human.eye, human.gaze
            parts = parts_of(human)
            self.parts[: len(parts)] = parts
            self.array[self.person] = measured(human), len(parts), human.uncertainty
        for (positions, rotations), poses in (
            (self.targets, (period.target, *period.other_targets)),
            (self.references, period.references),
        ):
            for k, pose in enumerate(poses):
                positions[k], rotations[k] = pose.translation, pose.rotation

    @property
    def part_count(self) -> int:
        return int(self.array[self.person[1]])


class CompiledState(KinematicState):
    """The kinematics the compiled period computed, with :class:`KinematicState`'s attributes."""

    def __init__(self, robot: RobotModel, q: np.ndarray, views: dict[str, Any]):
        self.robot = robot
        self.q = q
        positions, rotations, J = views["ee_position"], views["ee_rotation"], views["J"]
        self.end_effectors = [
            EndEffector(positions[k], rotations[k], J[6 * k : 6 * k + 6]) for k in range(len(positions))
        ]
        first = self.end_effectors[0]
        self.p_ee, self.R_ee, self.J = first.p, first.R, first.J
        self._J_world = views["J_world"]
        self.capsule_ends = views["capsule_ends"]
        self.capsule_a, self.capsule_b = self.capsule_ends[:, 0], self.capsule_ends[:, 1]
        self._m = float(views["m"])

    @property
    def m(self) -> float:
        return self._m


def _pairs(rows: np.ndarray) -> Pairs:
    """Pairs from the core's rows of :data:`PAIR`."""
    column = lambda name: rows[:, PAIR.index(name)]  # noqa: E731
    body, obstacle = column("body").astype(np.intp), column("obstacle").astype(np.intp)
    return Pairs(body, obstacle, column("distance"), column("p_robot"), column("p_obstacle"), column("normal"))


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
        self.inputs = Inputs(Layout(self.core.input_fields()))
        self.outputs = Layout(self.core.output_fields())
        self.monitored = Layout(self.core.monitored_fields())
        self._pushed: dict[str, dict] = {}

    def covers(self, terms: dict[str, Term], period: Period) -> bool:
        """Whether the core can run this period: the built-in terms come in the core's order
        (``_core.SECTIONS``) with values the core knows, every other term is switched off, and the
        period gives r(t) of every end effector or of none."""
        mirrored = []
        for section, term in terms.items():
            if type(term) in TERM_CLASSES:
                mirrored.append(section)
            elif term.values.get("enabled") is not False:
                return False
        return (
            mirrored == list(_core.SECTIONS) and len(period.references) in (0, period.tasks) and self._configured(terms)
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
        self,
        controller,
        q,
        trajectories: list[Trajectory],
        steps: int,
        first: Period,
        motion: Motion | None,
        plant: MujocoPlant | None = None,
    ) -> dict[str, Any]:
        """A whole offline run from rest at ``q`` (core/run.hpp): ``steps`` periods following
        ``trajectories`` (one per end effector) among ``first``'s obstacles and person, the person
        moved by ``motion`` (None: still, their velocity not measured) as offline_person.human_of moves
        them; the result's rows as arrays (t, q, qd, ee_position, …, solve_time_us; status a
        list), the metrics of solver/runner.py's measure. On ``plant`` (just built, not yet read;
        None: the kinematic plant) the core steps it, and q_command, contact_force and
        contact_with (what was touched, by name, or None) come back too; raises PlantError when
        its physics fails. ``covers_run`` is asked first (and ``plant_available`` for a plant)."""
        human = first.human
        times = [k * first.dt for k in range(steps + 1)]
        still = np.zeros((steps + 1, 3))
        try:
            rows = self.core.run(
                trajectories=[compiled_trajectory(t) for t in trajectories],
                q0=np.asarray(q, float),
                dt=first.dt,
                steps=steps,
                obstacles=packed(first.obstacles),
                has_human=human is not None,
                eye=np.zeros(3) if human is None else human.eye,
                gaze=np.ones(3) if human is None else human.gaze,
                parts=parts_of(human),
                measured=motion is not None,
                offsets=still if motion is None else np.array([motion.offset(t) for t in times]),
                velocities=still if motion is None else np.array([motion.velocity(t) for t in times]),
                plant=None if plant is None else compiled_plant(plant, steps + 1),
            )
        except _core.PlantFailure as failure:
            raise PlantError(str(failure)) from None
        if plant is not None:
            rows["contact_with"] = [None if g < 0 else plant.names[g] for g in rows["contact_with"].tolist()]
        return rows

    def _configured(self, terms: dict[str, Term]) -> bool:
        """Pushes the parameters when a term's values were replaced since the last period; False
        while one is a parameter or a choice the core does not know (added to a term in Python
        only): the period runs in Python."""
        values = {section: terms[section].values for section in _core.SECTIONS}
        if any(self._pushed.get(section) is not v for section, v in values.items()):
            try:
                self.core.configure(core_parameters(terms))
            except ValueError:
                return False
            self._pushed = values
        return True

    def _fill(self, controller, q, period: Period) -> np.ndarray:
        """The period's inputs written into :attr:`inputs` (the person among them); the given obstacles packed."""
        self.inputs.fill(controller, q, period)
        return packed(period.obstacles)

    def step(self, controller, q, period: Period) -> tuple[np.ndarray, str, KinematicState, dict, float]:
        """One period as ``controller.step`` computes it: (qd, status, state, info, time scale).

        Updates the controller's previous command, monitor scale, stopped-period count, latch and
        protective stop.
        """
        obstacles = self._fill(controller, q, period)
        parts = self.inputs.part_count if period.human is not None else 0
        bodies = len(self.robot.capsules)
        pairs_room = PAIR.size * bodies * (len(obstacles) + parts) + self.monitored.size * bodies * parts
        out = np.empty(self.outputs.size + pairs_room)
        status, stopped, latched, pairs, gaze, clipped, monitored = self.core.step(self.inputs.array, obstacles, out)
        views = {name: self.outputs.view(out, name) for name in self.outputs.fields}
        qd = views["qd"]
        controller.previous_qd, controller.stopped_periods, controller.latched = qd, stopped, latched
        controller.previous_ssm_scale = float(views["ssm_scale"])
        controller.protective, controller.clear_time = bool(views["protective"]), float(views["clear_time"])
        controller.resume_scale = float(views["resume_scale"])
        info: dict[str, Any] = {}
        start = self.outputs.size
        if pairs >= 0:
            info["pairs"] = _pairs(out[start : start + PAIR.size * pairs].reshape(pairs, PAIR.size))
            start += PAIR.size * pairs
        if monitored >= 0:
            rows = out[start : start + self.monitored.size * monitored].reshape(monitored, self.monitored.size)
            column = lambda name: rows[:, self.monitored.index(name)]  # noqa: E731
            watch = _pairs(column("pair"))
            closest = int(np.argmin(watch.distance))
            estimated = period.human.uncertainty
            info["separation"] = Separation(
                watch, column("human_speed"), column("allowed"), column("row"), closest, estimated
            )
        if gaze:
            info["gaze_point"], info["gaze_distance"] = views["gaze_point"], float(views["gaze_distance"])
        if clipped >= 0:
            info["hessian_clipped"] = clipped
        state = CompiledState(self.robot, np.array(q, float), views)
        return qd, status, state, info, float(views["time_scale"])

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
