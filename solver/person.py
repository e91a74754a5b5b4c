"""The person's body: capsules between named joints, a head sphere, and how the person moves
(docs/method.md §9).

A body is built from joint positions that :func:`solver.scenario.validate_body` has checked
(every name optional) and radii that :func:`solver.scenario.validate_radii` has checked (every
part optional, the rest from :data:`RADII`). It is immutable: :meth:`Body.moved` returns a new
one. The solver sees it in two ways: :meth:`Body.capsules`, where the person is now (speed and
separation monitoring, docs/method.md §10), and :meth:`Body.obstacles`, where the person will be
over the prediction horizon (the distance damper, docs/method.md §4, §9).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.geometry import Obstacle

JOINTS = (
    "head",
    "neck",
    "pelvis",
    "shoulder_left",
    "elbow_left",
    "wrist_left",
    "shoulder_right",
    "elbow_right",
    "wrist_right",
)
# Default radii [m]: the 95th percentile of the 4,082 men of the ANSUR II public data (Gordon et
# al. 2014), as docs/method.md §9 derives them: half the head length, the neck's, the flexed
# biceps' and the flexed forearm's circumference over 2π, half the hip breadth (the torso's widest).
RADII = {"head": 0.106, "neck": 0.071, "torso": 0.194, "shoulder": 0.067, "upper_arm": 0.067, "forearm": 0.056}
# The parts: (name, radius key, first joint, second joint); the head is a sphere (both joints the head).
PARTS = (
    ("head", "head", "head", "head"),
    ("neck", "neck", "head", "neck"),
    ("torso", "torso", "neck", "pelvis"),
    ("shoulder_left", "shoulder", "neck", "shoulder_left"),
    ("upper_arm_left", "upper_arm", "shoulder_left", "elbow_left"),
    ("forearm_left", "forearm", "elbow_left", "wrist_left"),
    ("shoulder_right", "shoulder", "neck", "shoulder_right"),
    ("upper_arm_right", "upper_arm", "shoulder_right", "elbow_right"),
    ("forearm_right", "forearm", "elbow_right", "wrist_right"),
)


@dataclass(frozen=True)
class Capsules:
    """The parts of a body as arrays.

    Attributes:
        names: (P,) part names (``head``, ``torso``, ``forearm_left``, …), in the order of :data:`PARTS`.
        ends: (P, 2, 3) each part's segment ends [m]; the head's two ends coincide.
        radius: (P,) [m].
        velocity: (P, 3) each part's velocity, the mean of its two joints' [m/s], or None when the
            body's velocity is not measured.
        spread: (P,) half the difference of its two joints' speeds, ½‖v_b − v_a‖ [m/s]: no point of
            the part moves faster than ``velocity`` by more (docs/method.md §9).
    """

    names: tuple[str, ...]
    ends: np.ndarray
    radius: np.ndarray
    velocity: np.ndarray | None = None
    spread: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.names)


@dataclass(frozen=True)
class Body:
    """The person as capsules between named joints plus a head sphere (docs/method.md §9).

    A part exists when both its joints are known; the head sphere when ``head`` is.

    Attributes:
        joints: joint name (one of :data:`JOINTS`) → world position [m], (3,) arrays.
        radii: radius key (one of :data:`RADII`) → radius [m], every key present.
        velocities: joint name → velocity [m/s] for every joint in ``joints`` (an estimate's,
            docs/method.md §10.2), or None when the body's velocity is not measured.
    """

    joints: dict[str, np.ndarray]
    radii: dict[str, float]
    velocities: dict[str, np.ndarray] | None = None

    @classmethod
    def from_dict(cls, joints: dict[str, list[float]], radii: dict[str, float] | None = None) -> Body:
        """A body from validated joint positions [m] and radius overrides [m] (absent: :data:`RADII`)."""
        return cls(
            {name: np.asarray(joints[name], float) for name in JOINTS if name in joints}, {**RADII, **(radii or {})}
        )

    def with_head(self, eye: np.ndarray) -> Body:
        """This body, with its head at ``eye`` [m] when it has no ``head`` joint."""
        if "head" in self.joints:
            return self
        joints = {"head": np.asarray(eye, float), **self.joints}
        if self.velocities is None:
            return Body(joints, self.radii)
        # the eyes move with the body: at the neck's velocity, else the mean joint's
        if "neck" in self.velocities:
            head = self.velocities["neck"]
        else:
            head = np.mean(list(self.velocities.values()), axis=0) if self.velocities else np.zeros(3)
        return Body(joints, self.radii, {"head": head, **self.velocities})

    def with_velocity(self, velocity: np.ndarray) -> Body:
        """This body with every joint moving at ``velocity`` [m/s] (a person translating as a whole)."""
        v = np.asarray(velocity, float)
        return Body(self.joints, self.radii, {name: v for name in self.joints})

    def capsules(self) -> Capsules:
        """The parts this body has, where they are now, with their velocities when measured."""
        parts = [p for p in PARTS if p[2] in self.joints and p[3] in self.joints]
        ends = np.array([(self.joints[a], self.joints[b]) for _, _, a, b in parts]).reshape(-1, 2, 3)
        radius = np.array([self.radii[p[1]] for p in parts])
        names = tuple(p[0] for p in parts)
        if self.velocities is None:
            return Capsules(names, ends, radius)
        ends_velocity = np.array([(self.velocities[a], self.velocities[b]) for _, _, a, b in parts]).reshape(-1, 2, 3)
        spread = 0.5 * np.linalg.norm(ends_velocity[:, 1] - ends_velocity[:, 0], axis=1)
        return Capsules(names, ends, radius, ends_velocity.mean(axis=1), spread)

    def moved(self, offset: np.ndarray) -> Body:
        """The body translated by ``offset`` [m] (its velocities kept)."""
        return Body({name: p + offset for name, p in self.joints.items()}, self.radii, self.velocities)

    def obstacles(self, horizon: float) -> list[Obstacle]:
        """The parts as obstacles for the distance damper: each capsule swept along its velocity
        times ``horizon`` (the union of its translates over the horizon), moving at that velocity,
        its radius grown by ``spread · horizon`` so that the sweep holds a part whose two ends move
        differently (docs/method.md §9).

        Without measured velocities (or with a zero horizon) they are the body where it is: a
        keep-out volume of the last known body, say.

        Args:
            horizon: the prediction horizon [s].
        """
        capsules = self.capsules()
        count = len(capsules)
        velocity = np.zeros((count, 3)) if capsules.velocity is None else capsules.velocity
        spread = np.zeros(count) if capsules.spread is None else capsules.spread
        return [
            Obstacle(
                f"person.{name}",
                "capsule",
                a=a.copy(),
                b=b.copy(),
                radius=float(r + s * horizon),
                center=(a + b) / 2,
                velocity=v.copy(),
                sweep=v * horizon,
            )
            for name, (a, b), r, v, s in zip(capsules.names, capsules.ends, capsules.radius, velocity, spread)
        ]


@dataclass(frozen=True)
class Motion:
    """How the person moves in an offline run: validated ``human.motion`` entries, each
    translating the body and the eyes at ``velocity`` [m/s] from ``from`` to ``to`` [s], with
    no two entries overlapping (docs/scenarios.md)."""

    entries: tuple[dict, ...] = ()

    def offset(self, t: float) -> np.ndarray:
        """How far the person has moved by time ``t`` [s] since the start [m]."""
        moved = np.zeros(3)
        for e in self.entries:
            moved += np.asarray(e["velocity"]) * min(max(t - e["from"], 0.0), e["to"] - e["from"])
        return moved

    def velocity(self, t: float) -> np.ndarray:
        """The person's velocity at time ``t`` [s]: the entry's with ``from ≤ t < to``, else zero [m/s]."""
        for e in self.entries:
            if e["from"] <= t < e["to"]:
                return np.asarray(e["velocity"], float)
        return np.zeros(3)
