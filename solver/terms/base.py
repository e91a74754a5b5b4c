"""The interface every term of docs/method.md implements: declared parameters, slack columns, a QP block."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pinocchio as pin

from solver.geometry import Obstacle
from solver.kinematics import KinematicState
from solver.params import Parameter, Section
from solver.person import Body
from solver.qp import Layout, QpBlock


@dataclass
class Human:
    """The person: eyes, gaze, body and velocity (docs/method.md §7, §9, §10).

    Attributes:
        eye: G1, the eyes [m].
        gaze: G2 − G1, the gaze direction (any non-zero length).
        body: the body (:class:`solver.person.Body`), or None: then the person is the head sphere
            at the eyes, with the default radius.
        velocity: the whole person's measured velocity [m/s], or None when it is not measured:
            then, unless the body carries its joints' own velocities (an estimate's), the damper
            takes the person as still and speed and separation monitoring assumes
            ``ssm.human_speed`` toward the robot.
        uncertainty: how far the person may be from where the data puts them [m] (the
            estimate's, docs/method.md §10.2), added to speed and separation monitoring's Z.
    """

    eye: np.ndarray
    gaze: np.ndarray
    body: Body | None = None
    velocity: np.ndarray | None = None
    uncertainty: float = 0.0

    def figure(self) -> Body:
        """The body the robot keeps clear of: ``body`` (its head at the eyes if it has none),
        or the head sphere at the eyes; moving at ``velocity`` when its joints carry none."""
        figure = (self.body or Body.from_dict({})).with_head(self.eye)
        if figure.velocities is None and self.velocity is not None:
            return figure.with_velocity(self.velocity)
        return figure

    def moved(self, offset: np.ndarray) -> Human:
        """The person translated by ``offset`` [m] (eyes and body; gaze, velocity and uncertainty kept)."""
        body = None if self.body is None else self.body.moved(offset)
        return replace(self, eye=self.eye + offset, body=body)


@dataclass
class Period:
    """What a term needs to know about the current period besides the kinematics.

    Attributes:
        t: time since the start of the current trajectory [s].
        dt: control period T [s].
        duration: T_f of the current trajectory [s].
        target: the reference pose r(t + T) of the (first) end effector.
        obstacles: the obstacles now.
        human: the person, or None.
        q_weight: the joint-velocity cost weight (Q = q_weight·I).
        force_relaxation: set by the fallback ladder (docs/method.md §12).
        secondary: False when the fallback ladder has dropped the secondary objectives.
        other_targets: r(t + T) of the robot's other end effectors (``robot.ee_frames[1:]``).
        task_scale: factor on ṙ, lowered by the fallback ladder and the singularity guard
            (docs/method.md §12, §11).
        qd_lower, qd_upper: the period's box on qd (joint limits and acceleration), set by the
            controller once per period.
        qd_previous: the command of the previous period [rad/s], set by the controller.
        references: r(t) of every end effector, in the order of ``robot.ee_frames`` (empty when
            the caller does not know it; relaxation's return then keeps its envelope only).
        separation: the robot and the person for speed and separation monitoring
            (:class:`solver.terms.ssm.Separation`, docs/method.md §10), set by the controller;
            None while monitoring is off or there is no person.
    """

    t: float
    dt: float
    duration: float
    target: pin.SE3
    obstacles: list[Obstacle] = field(default_factory=list)
    human: Human | None = None
    q_weight: float = 1.0
    force_relaxation: bool = False
    secondary: bool = True
    other_targets: tuple[pin.SE3, ...] = ()
    task_scale: float = 1.0
    qd_lower: np.ndarray | None = None
    qd_upper: np.ndarray | None = None
    qd_previous: np.ndarray | None = None
    references: tuple[pin.SE3, ...] = ()
    separation: Any = None

    @property
    def tasks(self) -> int:
        """How many end effectors are tracked."""
        return 1 + len(self.other_targets)


class Term:
    """A term of the method: declared parameters, slack columns, and a QP block.

    Subclasses set ``section`` (the scenario key), ``doc`` and ``parameters``, and may
    override :meth:`check` for rules across parameters.
    """

    section: str = ""
    doc: str = ""
    parameters: list[Parameter] = []

    def __init__(self, values: dict[str, Any] | None = None):
        self.settings = Section(self.section, self.parameters, self.doc)
        self.configure(values or {})

    @property
    def values(self) -> dict[str, Any]:
        return self.settings.values

    def validated(self, updates: dict[str, Any]) -> dict[str, Any]:
        """The values with ``updates`` applied, or ScenarioError; changes nothing."""
        values = self.settings.checked(updates)
        self.check(values)
        return values

    def configure(self, updates: dict[str, Any]) -> None:
        """Applies ``updates`` if they are all valid; otherwise raises and changes nothing."""
        self.settings.values = self.validated(updates)

    def check(self, values: dict[str, Any]) -> None:
        """Raises ScenarioError when ``values`` break a rule across parameters."""

    def reserve(self, period: Period, layout: Layout) -> None:
        """Asks ``layout`` for the slack columns this term needs this period."""

    def block(self, state: KinematicState, period: Period, layout: Layout) -> QpBlock | None:
        """This term's contribution to the period's QP, or None when it adds nothing."""
        raise NotImplementedError
