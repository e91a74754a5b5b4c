"""The simulated arm the live session's commands can drive (docs/method.md §15).

With the ``kinematic`` plant the next configuration is ``q + T·qd``. With ``mujoco`` each
period's command drives :class:`solver.plant.MujocoPlant`: the controller works from the joints
it reads back, the viewer draws the simulated arm (and the commanded one as a ghost), and the
state reports the period's largest contact. The obstacles and the person are bodies of the
simulation, moved to where the session has them every period; adding, removing or reshaping
an obstacle, or switching the body on or off, rebuilds the simulation at the arm's current
joints, at rest.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from solver.errors import ScenarioError
from solver.geometry import Obstacle
from solver.plant import PART_FORCE_LIMIT, Contact, MujocoPlant
from solver.scenario import PLANTS, validate_plant


def _shape(o: Obstacle) -> tuple:
    """An obstacle's id, shape and geometry about its centre (a box's size and axes; a sphere's or
    capsule's radius and ends)."""
    if o.shape == "box":
        return (o.id, o.shape, *np.round(np.concatenate([o.size, o.rotation.ravel()]), 9))
    return (o.id, o.shape, o.radius, *np.round(np.concatenate([o.a - o.center, o.b - o.center]), 9))


def _layout(obstacles: list[Obstacle], part_names: tuple[str, ...]) -> tuple:
    """What the simulation is built with, apart from where things are: each obstacle's shape
    about its centre, and the person's parts."""
    return tuple(_shape(o) for o in obstacles), part_names


class PlantMixin:
    """The plant's part of :class:`app.session.Session`: ``plant`` (None when kinematic),
    ``plant_spec`` (the validated ``plant`` section), ``q_command`` and the last ``contact``."""

    def _load_plant(self, spec: dict, kind: str | None) -> None:
        """Takes the scenario's ``plant`` section, its kind replaced by ``kind`` when given."""
        self.plant_spec = validate_plant({**spec, **({"kind": kind} if kind else {})})
        self.plant = None

    def set_plant(self, kind: str) -> None:
        """Switches what the commands drive: ``kinematic`` or ``mujoco`` (the simulation starts at
        the arm's joints, at rest).

        Raises:
            ScenarioError: (field ``kind``) another kind; the session is unchanged.
        """
        if kind not in PLANTS:
            raise ScenarioError("kind", f"expected one of {', '.join(PLANTS)}, got {kind!r}")
        with self.lock:
            self._detach()  # the compiled loop takes the new plant when it attaches again
            self.plant_spec = {**self.plant_spec, "kind": kind}
            self._rebuild_plant()
            self.version += 1
        self.on_change()

    def _rebuild_plant(self) -> None:
        """The simulation for the session's scene, its arm at rest at ``q``; None when kinematic."""
        self.q_command = self.q.copy()
        self.contact = Contact()
        self.plant = None
        self.plant_layout = None
        self.plant_fresh = True  # not yet handed to the compiled loop
        if self.plant_spec["kind"] == "mujoco":
            obstacles, parts = self._plant_scene()
            self.plant = MujocoPlant(self.robot, self.q, self.dt, self.plant_spec, obstacles, self._parts_now)
            self.plant_layout = _layout(obstacles, parts.names)

    def _plant_changed(self, obstacles: list[Obstacle], parts) -> bool:
        """Whether what the simulation is made of (``obstacles``' ids and shapes, the person's
        ``parts``: :meth:`_plant_scene`) differs from what it was built with."""
        return _layout(obstacles, parts.names) != self.plant_layout

    def _absorb_contact(self, forces: np.ndarray, touched: np.ndarray) -> None:
        """The largest of the compiled loop's contacts (force [N] and geom id, -1 for none, per
        period) as the state's ``contact``."""
        k = int(np.argmax(forces))
        geom = int(touched[k])
        name = self.plant.names[geom] if 0 <= geom < len(self.plant.names) else None
        self.contact = Contact(float(forces[k]), name)

    def _plant_scene(self) -> tuple[list[Obstacle], Any]:
        """The obstacles as the simulation takes them (still between periods: the session moves
        them) and the person's parts now, which :meth:`_advance_plant` reaches by the period's end."""
        obstacles = [
            Obstacle(o.id, o.shape, o.a, o.b, o.radius, o.center, o.size, o.rotation) for o in self.obstacles.values()
        ]
        self.plant_parts = self._human().figure().capsules()
        return obstacles, self.plant_parts

    def _parts_now(self, t: float):
        """The person's parts at ``t`` as the simulation asks: where the session last put them."""
        return self.plant_parts

    def _read_plant(self) -> np.ndarray:
        """The joints the controller works from this period: the readings, estimated (docs/method.md §15)."""
        return self.plant.controller_joints(self.plant.read())

    def _advance_plant(self, qd: np.ndarray) -> None:
        """Drives the simulation for one period with ``qd`` [rad/s]; ``q`` becomes its joints."""
        obstacles, parts = self._plant_scene()
        if self._plant_changed(obstacles, parts):
            self._rebuild_plant()
        self.plant.place_obstacles(obstacles)
        self.contact = self.plant.advance(qd)
        self.q_command = self.plant.q_command.copy()
        self.q = self.plant.q

    def plant_state(self) -> dict[str, Any]:
        """``GET /api/state``'s ``plant``: the kind; with ``mujoco`` the commanded joints, the last
        period's largest contact [N], what it touched, and whether that exceeds ISO/TS 15066's
        quasi-static limit for a body part touched (docs/method.md §15)."""
        with self.lock:
            out: dict[str, Any] = {"kind": self.plant_spec["kind"]}
            if self.plant is not None:
                touched = self.contact.touched
                person = touched is not None and touched.startswith("person.")
                limit = PART_FORCE_LIMIT[touched.removeprefix("person.")] if person else None
                out |= {
                    "q_command": self.q_command.tolist(),
                    "contact_force": self.contact.force,
                    "contact_with": touched,
                    "contact_limit": limit,
                    "contact_limit_exceeded": limit is not None and self.contact.force > limit,
                }
            return out
