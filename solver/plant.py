"""The plant: a simulated robot with mass, gravity, joint servos and contacts (MuJoCo), driven
by an offline run's commands and read back each period (docs/method.md §15).

The MuJoCo model is written from the controller's own robot: the bodies of the reduced
Pinocchio model (its joint placements, masses and inertias, the locked joints' links merged
in), the controlled joints as hinges with the URDF's limits and damping, and the controller's
collision capsules as the contact geometry. The obstacles are bodies too (static, or moved at
their velocity), and so are the person's body parts (moved by their motion or recording), so
that a contact is measured (``mj_contactForce``), not inferred.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin

from solver.errors import PlantError
from solver.geometry import Obstacle
from solver.person import PARTS, Capsules
from solver.robot import RobotModel
from solver.robots import BUILT_IN

MAX_PHYSICS_STEP = 0.001  # [s] the physics runs at 1 kHz or faster
SERVO_BANDWIDTH = 2 * math.pi * 20.0  # [rad/s] ω of every joint's servo (docs/method.md §15)
# Contact filter: the robot's geoms touch the world's (obstacles, the person), never each other
# (the controller does not avoid self-collision, and neighbouring capsules overlap at the joints),
# and the world's geoms never touch each other.
ROBOT, WORLD = 1, 2
# σ_w: how far a joint moves in one period other than its servo was commanded [rad] (the servo's
# own residual, measured under 0.4 mrad over s1-vertical): the joint estimate's process noise.
UNCOMMANDED_MOTION = 1e-4


def estimate_gain(encoder_noise: float) -> float:
    """The gain K of the joint estimate (docs/method.md §15): the steady-state Kalman gain of a
    random walk of step ``UNCOMMANDED_MOTION`` read through ``encoder_noise`` [rad]; 1 (the
    reading as it is) without noise."""
    if encoder_noise == 0.0:
        return 1.0
    ratio = (UNCOMMANDED_MOTION / encoder_noise) ** 2
    return (math.sqrt(ratio**2 + 4.0 * ratio) - ratio) / 2.0


@dataclass
class Contact:
    """The largest contact of one period between the robot and anything else.

    Attributes:
        force: the largest total force on one touched thing over the period's physics steps [N]
            (0 without a contact).
        touched: what it was (an obstacle id, a body part such as ``person.forearm_right``), or None.
    """

    force: float = 0.0
    touched: str | None = None


def servo_gains(robot: RobotModel, q: np.ndarray, bandwidth: float = SERVO_BANDWIDTH) -> tuple[np.ndarray, np.ndarray]:
    """The joint servos' PD gains: critically damped at ``bandwidth`` [rad/s] on the inertia each
    joint sees, the diagonal of the joint-space inertia matrix M(q) (docs/method.md §15).

    Returns:
        kp [N·m/rad], kd [N·m·s/rad], one per joint.
    """
    inertia = np.diag(pin.crba(robot.model, robot.model.createData(), np.asarray(q, float)))
    return inertia * bandwidth**2, 2.0 * inertia * bandwidth


def _vector(values) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def _quaternion(rotation: np.ndarray) -> str:
    q = pin.Quaternion(np.asarray(rotation, float))
    return _vector((q.w, q.x, q.y, q.z))


def _segment_geom(parent: ET.Element, name: str, a, b, radius: float, group: int) -> None:
    """A capsule from ``a`` to ``b`` [m] in ``parent``'s frame, or a sphere where they coincide."""
    attributes = {"name": name, "contype": str(group), "conaffinity": str(WORLD if group == ROBOT else ROBOT)}
    if np.linalg.norm(np.subtract(b, a)) < 1e-9:
        ET.SubElement(parent, "geom", type="sphere", pos=_vector(a), size=f"{radius:.9g}", **attributes)
    else:
        ET.SubElement(parent, "geom", type="capsule", fromto=_vector([*a, *b]), size=f"{radius:.9g}", **attributes)


def _obstacle_geom(parent: ET.Element, obstacle: Obstacle, origin: np.ndarray) -> None:
    """``obstacle``'s shape in a body whose frame sits at ``origin`` [m] (world axes)."""
    if obstacle.shape == "box":
        ET.SubElement(
            parent,
            "geom",
            name=obstacle.id,
            type="box",
            pos=_vector(obstacle.center - origin),
            quat=_quaternion(obstacle.rotation),
            size=_vector(np.asarray(obstacle.size) / 2),
            contype=str(WORLD),
            conaffinity=str(ROBOT),
        )
    else:
        _segment_geom(parent, obstacle.id, obstacle.a - origin, obstacle.b - origin, obstacle.radius, WORLD)


def mjcf(
    robot: RobotModel,
    kp: np.ndarray,
    kd: np.ndarray,
    timestep: float,
    obstacles: list[Obstacle],
    parts: Capsules | None,
    gravity_compensation: bool = True,
) -> str:
    """The MuJoCo model (MJCF) of ``robot`` with its servos, the obstacles and the person's parts.

    Each joint carries a position actuator (gain ``kp``, its control the joint target) and a
    velocity actuator (gain ``kd``, its control the commanded velocity, fed forward), their sum
    clamped to the URDF's effort limit. Gravity is compensated on top of it (the bodies'
    ``gravcomp``), as the controllers of Baxter and Panda do with their own models. A velocity
    servo has ``kp = 0``. The obstacles and the person's parts are mocap bodies (moved by the
    run, or by the live session, never by the physics).
    """
    model = robot.model
    root = ET.Element("mujoco", model=robot.name)
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    ET.SubElement(root, "option", timestep=f"{timestep:.9g}", integrator="implicitfast", gravity="0 0 -9.81")
    world = ET.SubElement(root, "worldbody")
    bodies = {0: world}
    for j in range(1, model.njoints):
        placement, inertia = model.jointPlacements[j], model.inertias[j]
        body = ET.SubElement(
            bodies[model.parents[j]],
            "body",
            name=model.names[j],
            pos=_vector(placement.translation),
            quat=_quaternion(placement.rotation),
            gravcomp="1" if gravity_compensation else "0",
        )
        bodies[j] = body
        rotational = inertia.inertia  # about the centre of mass, in the body's axes
        ET.SubElement(
            body,
            "inertial",
            pos=_vector(inertia.lever),
            mass=f"{inertia.mass:.9g}",
            fullinertia=_vector([rotational[i, j] for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))]),
        )
        v = model.joints[j].idx_v
        effort = model.effortLimit[v]
        ET.SubElement(
            body,
            "joint",
            name=model.names[j],
            type="hinge",
            axis=_vector(_axis(model.joints[j])),
            range=_vector((model.lowerPositionLimit[v], model.upperPositionLimit[v])),
            damping=f"{model.damping[v]:.9g}",
            actuatorfrcrange=_vector((-effort, effort)),
        )
    for capsule in robot.capsules:
        _segment_geom(
            bodies[capsule.joint], f"robot/{capsule.name}", capsule.a_joint, capsule.b_joint, capsule.radius, ROBOT
        )
    for obstacle in obstacles:
        body = ET.SubElement(world, "body", name=f"obstacle/{obstacle.id}", pos=_vector(obstacle.center), mocap="true")
        _obstacle_geom(body, obstacle, obstacle.center)
    for name, (a, b), radius in zip(parts.names, parts.ends, parts.radius) if parts is not None else ():
        body = ET.SubElement(world, "body", name=f"person.{name}", mocap="true")
        half = np.linalg.norm(b - a) / 2
        _segment_geom(body, f"person.{name}", [0.0, 0.0, -half], [0.0, 0.0, half], radius, WORLD)
    actuators = ET.SubElement(root, "actuator")
    for j in range(1, model.njoints):
        name, v = model.names[j], model.joints[j].idx_v
        ET.SubElement(actuators, "position", name=f"{name}/position", joint=name, kp=f"{kp[v]:.9g}")
        ET.SubElement(actuators, "velocity", name=f"{name}/velocity", joint=name, kv=f"{kd[v]:.9g}")
    return ET.tostring(root, encoding="unicode")


def _axis(joint) -> np.ndarray:
    """The rotation axis of a revolute Pinocchio joint, in its frame."""
    kind = joint.shortname()
    if kind in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        return np.eye(3)["XYZ".index(kind[-1])]
    if kind == "JointModelRevoluteUnaligned":
        return np.asarray(joint.extract().axis, float)
    raise PlantError(f"the plant models revolute joints only, got {kind}")


class MujocoPlant:
    """The simulated robot of an offline run (docs/method.md §15).

    Each period the servos get the controller's command, after ``latency``, and the physics runs
    one control period in steps of at most ``MAX_PHYSICS_STEP``. A position servo integrates the
    command it has into its joint target step by step (``q_command`` is the command integrated as
    sent); a velocity servo follows the command's velocity alone. :meth:`read` gives the joints
    as the encoders do, with their noise.

    Args:
        robot: the controller's robot.
        q0: the start configuration [rad]; the arm starts there at rest.
        dt: the control period T [s].
        plant: the scenario's validated ``plant`` section.
        obstacles: the obstacles at t = 0.
        person: the true person's parts at time t [s] (their capsules), or None without a person.
        gravity_compensation: whether the servos compensate gravity (as the real ones do).

    Raises:
        PlantError: a joint that is not revolute.
    """

    def __init__(
        self,
        robot: RobotModel,
        q0: np.ndarray,
        dt: float,
        plant: dict,
        obstacles: list[Obstacle],
        person: Callable[[float], Capsules] | None = None,
        gravity_compensation: bool = True,
    ):
        self.robot, self.dt = robot, dt
        self.substeps = math.ceil(dt / MAX_PHYSICS_STEP - 1e-9)
        self.timestep = dt / self.substeps
        spec = BUILT_IN.get(robot.name)
        kp, kd = servo_gains(robot, spec.q_home if spec else q0)
        if plant["servo"] == "velocity":
            kp = np.zeros_like(kp)
        self.person = person
        self.parts = person(0.0) if person is not None else None
        self.model = mujoco.MjModel.from_xml_string(
            mjcf(robot, kp, kd, self.timestep, obstacles, self.parts, gravity_compensation)
        )
        self.data = mujoco.MjData(self.model)
        self.data.qpos[:] = q0
        self.obstacle_bodies = {o.id: self.model.body(f"obstacle/{o.id}").mocapid[0] for o in obstacles}
        self.moving = [(self.obstacle_bodies[o.id], o) for o in obstacles if o.velocity.any()]
        self.part_bodies = (
            [self.model.body(f"person.{name}").mocapid[0] for name in self.parts.names] if self.parts else []
        )
        self.part_geoms = [self.model.geom(f"person.{name}").id for name in self.parts.names] if self.parts else []
        robot_geoms = [self.model.geom(f"robot/{c.name}").id for c in robot.capsules]
        self.is_robot = np.zeros(self.model.ngeom, bool)
        self.is_robot[robot_geoms] = True
        self.names = [self.model.geom(g).name for g in range(self.model.ngeom)]
        self.latency_steps = int(round(plant["latency"] / self.timestep))
        self.in_flight: deque[np.ndarray] = deque()  # the commands of the coming physics steps, oldest first
        self.applied = np.zeros(robot.nv)  # the command the servos follow now [rad/s]
        self.q_command = np.asarray(q0, float).copy()  # the integrated command, as sent [rad]
        self.target = self.q_command.copy()  # the integrated command, as the servos have it so far [rad]
        self.noise = plant["encoder_noise"]
        self.gain = estimate_gain(self.noise)
        self.estimate = self.q_command.copy()  # the joints as the controller estimates them [rad]
        self.estimated_target = self.target.copy()  # the servos' target at the last estimate
        self.rng = np.random.default_rng(plant["seed"])
        self.time = 0.0
        self._place_world(0.0, self.parts)
        mujoco.mj_forward(self.model, self.data)

    @property
    def q(self) -> np.ndarray:
        """The simulated joints [rad], without the encoders' noise."""
        return self.data.qpos.copy()

    def read(self) -> np.ndarray:
        """The joints as the encoders give them: the simulated ones plus their noise [rad]."""
        return self.q + (self.rng.normal(0.0, self.noise, self.robot.nv) if self.noise > 0 else 0.0)

    def controller_joints(self, reading: np.ndarray) -> np.ndarray:
        """What the controller works from, given this period's ``reading`` [rad] (docs/method.md
        §15): the joint estimate (moved by what the servos were given since the last reading, then
        drawn toward the reading by the gain K), predicted by the commands still on their way to
        the servos (the integrated command less what the servos have been given of it)."""
        predicted = self.estimate + (self.target - self.estimated_target)
        self.estimate = predicted + self.gain * (np.asarray(reading, float) - predicted)
        self.estimated_target = self.target.copy()
        return self.estimate + (self.q_command - self.target)

    def advance(self, qd: np.ndarray) -> Contact:
        """Sends the command ``qd`` [rad/s] for one period and runs the physics through it.

        Returns:
            the period's largest contact between the robot and anything else.

        Raises:
            PlantError: when the physics goes unstable (MuJoCo's warnings, a non-finite state).
        """
        qd = np.asarray(qd, float)
        self.q_command = self.q_command + self.dt * qd
        end = self.person(self.time + self.dt) if self.person is not None else None
        start, contact = self.parts, Contact()
        moving_person = end is not None and not np.array_equal(start.ends, end.ends)
        for step in range(self.substeps):
            # Each physics step the newest command enters the line to the actuators; the one that
            # leaves it, latency later, is what the servos follow.
            self.in_flight.append(qd)
            if len(self.in_flight) > self.latency_steps:
                self.applied = self.in_flight.popleft()
            self.target = self.target + self.timestep * self.applied
            self.data.ctrl[0::2], self.data.ctrl[1::2] = self.target, self.applied
            fraction = (step + 1) / self.substeps
            if moving_person:  # the person's joints move on straight lines between periods
                parts = Capsules(end.names, start.ends + fraction * (end.ends - start.ends), end.radius)
                self._place_world(self.time + fraction * self.dt, parts)
            elif self.moving:
                self._place_world(self.time + fraction * self.dt, None)
            mujoco.mj_step(self.model, self.data)
            if self.data.ncon:
                force, touched = self._largest_contact()
                if force > contact.force:
                    contact = Contact(force, touched)
        self._check()  # MuJoCo's warnings stay counted: once a period finds them all
        self.time += self.dt
        self.parts = end
        return contact

    def place_obstacles(self, obstacles: list[Obstacle]) -> None:
        """Puts the obstacles where they are now (the live session's scene, each period): by id,
        their centres; each must be one the plant was built with, of the same shape and size."""
        for obstacle in obstacles:
            self.data.mocap_pos[self.obstacle_bodies[obstacle.id]] = obstacle.center

    def _place_world(self, t: float, parts: Capsules | None) -> None:
        """Moves the moving obstacles and the person's parts to where they are at ``t`` [s]."""
        for mocap, obstacle in self.moving:
            self.data.mocap_pos[mocap] = obstacle.center + t * obstacle.velocity
        if parts is None:
            return
        for mocap, geom, (a, b), radius in zip(self.part_bodies, self.part_geoms, parts.ends, parts.radius):
            axis = b - a
            length = np.linalg.norm(axis)
            self.data.mocap_pos[mocap] = (a + b) / 2
            if length > 1e-9:  # a part's length may change as a recording plays
                rotation = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), axis / length)
                self.data.mocap_quat[mocap] = (rotation.w, rotation.x, rotation.y, rotation.z)
                self.model.geom_size[geom, 1] = length / 2
                self.model.geom_rbound[geom] = radius + length / 2

    def _check(self) -> None:
        """Raises PlantError when MuJoCo warned (it resets an unstable simulation by itself) or the
        state is not finite."""
        count = int(mujoco.mjtWarning.mjNWARNING)
        warnings = [mujoco.mjtWarning(w).name for w in range(count) if self.data.warning[w].number > 0]
        if warnings or not np.isfinite(self.data.qpos).all() or not np.isfinite(self.data.qvel).all():
            names = ", ".join(warnings) or "a non-finite state"
            raise PlantError(f"the plant's physics went unstable at t = {self.data.time:.3f} s ({names})")

    def _largest_contact(self) -> tuple[float, str | None]:
        """The largest total contact force [N] between the robot and one touched thing in the
        physics step just taken, and what that thing is."""
        totals: dict[str, np.ndarray] = {}
        wrench = np.zeros(6)
        for i in range(self.data.ncon):
            contact = self.data.contact[i]
            robot_first = self.is_robot[contact.geom1]
            if robot_first == self.is_robot[contact.geom2]:
                continue
            mujoco.mj_contactForce(self.model, self.data, i, wrench)
            # The contact frame's rows are its axes in world coordinates, the normal first.
            force = contact.frame.reshape(3, 3).T @ wrench[:3]
            touched = self.names[contact.geom2 if robot_first else contact.geom1]
            totals[touched] = totals.get(touched, np.zeros(3)) + force
        if not totals:
            return 0.0, None
        touched, force = max(((name, float(np.linalg.norm(f))) for name, f in totals.items()), key=lambda x: x[1])
        return force, touched


# ISO/TS 15066:2016 Annex A, Table A.2: the maximum permissible quasi-static contact force per
# body region [N]; a transient contact may reach twice it. Each of the person's parts
# (solver/person.py PARTS) takes the lowest value of the regions it covers (docs/method.md §15).
QUASI_STATIC_FORCE_LIMIT = {
    "head": 65.0,  # the face (skull and forehead: 130)
    "neck": 150.0,
    "torso": 110.0,  # the abdomen (chest 140, pelvis 180, back and shoulders 210)
    "shoulder": 210.0,  # back and shoulders
    "upper_arm": 150.0,  # upper arms and elbow joints
    "forearm": 160.0,  # lower arms and wrist joints
}
TRANSIENT_FACTOR = 2.0
# By part name (``forearm_right``): the radius keys of PARTS name the region.
PART_FORCE_LIMIT = {name: QUASI_STATIC_FORCE_LIMIT[key] for name, key, _, _ in PARTS}


def person_contacts(contact_force: list[float], contact_with: list[str | None]) -> dict:
    """A plant run's contact summary: the largest contact force and, per body part of the person
    the robot touched, its largest force against ISO/TS 15066's limits (docs/method.md §15).

    Args:
        contact_force: the largest contact force of each period [N].
        contact_with: what each period's contact touched, or None.

    Returns:
        ``max_contact_force`` [N], ``contact_periods``, ``person_contacts`` (part → ``max_force``,
        ``quasi_static_limit``, ``transient_limit`` [N], ``exceeded``) and
        ``contact_limit_exceeded`` (some part's force above its quasi-static limit).
    """
    parts: dict[str, dict] = {}
    for force, touched in zip(contact_force, contact_with):
        if touched is None or not touched.startswith("person."):
            continue
        part = touched.removeprefix("person.")
        entry = parts.setdefault(part, {"max_force": 0.0, "quasi_static_limit": PART_FORCE_LIMIT[part]})
        entry["max_force"] = max(entry["max_force"], force)
    for entry in parts.values():
        entry["transient_limit"] = TRANSIENT_FACTOR * entry["quasi_static_limit"]
        entry["exceeded"] = entry["max_force"] > entry["quasi_static_limit"]
    return {
        "max_contact_force": float(max(contact_force, default=0.0)),
        "contact_periods": sum(touched is not None for touched in contact_with),
        "person_contacts": parts,
        "contact_limit_exceeded": any(entry["exceeded"] for entry in parts.values()),
    }
