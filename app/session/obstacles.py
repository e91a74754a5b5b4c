"""The session's obstacles: scenario specs, the shapes the controller gets, velocities estimated from moves."""

from __future__ import annotations

import time

import numpy as np

from solver.errors import ScenarioError, UnknownIdError
from solver.geometry import Obstacle
from solver.scenario import validate_obstacle

VELOCITY_HOLD = 0.15  # [s] a moved obstacle's estimated velocity lapses after this
MAX_ESTIMATED_SPEED = 2.0  # [m/s] bound on an estimated velocity
PERSON_IDS = "person."  # the person's parts as obstacles: person.head, person.torso, …; reserved


def estimated_velocity(moved: np.ndarray, since: float | None, now: float, dt: float) -> np.ndarray | None:
    """The velocity [m/s] of something moved by ``moved`` [m] since its previous move at
    ``since`` [s, monotonic]: None when there was none within :data:`VELOCITY_HOLD`; its speed at
    most :data:`MAX_ESTIMATED_SPEED`, and moves closer than a period ``dt`` count as ``dt`` apart."""
    if since is None or now - since >= VELOCITY_HOLD:
        return None
    velocity = moved / max(now - since, dt)
    speed = float(np.linalg.norm(velocity))
    return velocity * min(1.0, MAX_ESTIMATED_SPEED / speed) if speed > 0 else velocity


def check_not_reserved(obstacle_id: str, field: str) -> None:
    """Raises ScenarioError naming ``field`` for an id starting with :data:`PERSON_IDS`."""
    if obstacle_id.startswith(PERSON_IDS):
        raise ScenarioError(field, f"ids starting with {PERSON_IDS!r} are reserved for the person's parts")


class ObstaclesMixin:
    """The obstacles' part of :class:`app.session.Session`: ``obstacle_specs`` (as given),
    ``obstacles`` (as the controller gets them) and ``obstacle_moved`` (when each last moved)."""

    def _load_obstacles(self, specs: list[dict]) -> None:
        self.obstacles: dict[str, Obstacle] = {}
        self.obstacle_specs: dict[str, dict] = {}
        self.obstacle_moved: dict[str, float] = {}
        for spec in specs:
            self._put_obstacle(spec)

    def obstacle_list(self) -> list[dict]:
        with self.lock:
            return [dict(spec) for spec in self.obstacle_specs.values()]

    def add_obstacle(self, spec: dict) -> str:
        """Adds an obstacle (scenario form); an absent id is made up. Returns the id."""
        with self.lock:
            default_id = next(
                f"obstacle{i}" for i in range(len(self.obstacles) + 1) if f"obstacle{i}" not in self.obstacles
            )
            checked = validate_obstacle(spec, "obstacle", default_id)
            if checked["id"] in self.obstacles:
                raise ScenarioError("obstacle.id", f"an obstacle {checked['id']!r} exists already")
            check_not_reserved(checked["id"], "obstacle.id")
            self._put_obstacle(checked)
            self._edited()
            return checked["id"]

    def update_obstacle(self, obstacle_id: str, spec: dict) -> dict:
        """Moves or resizes obstacle ``obstacle_id``; its velocity is estimated from the move."""
        with self.lock:
            if obstacle_id not in self.obstacles:
                raise UnknownIdError(f"no obstacle {obstacle_id!r}; obstacles: {', '.join(self.obstacles) or 'none'}")
            checked = validate_obstacle({**spec, "id": obstacle_id}, "obstacle", obstacle_id)
            before, then = self.obstacles[obstacle_id], self.obstacle_moved.get(obstacle_id)
            self._put_obstacle(checked)
            now = time.monotonic()
            velocity = estimated_velocity(self.obstacles[obstacle_id].center - before.center, then, now, self.dt)
            if "velocity" not in checked and velocity is not None:
                self.obstacles[obstacle_id].velocity = velocity
            self.obstacle_moved[obstacle_id] = now
            self._edited()
            return checked

    def remove_obstacle(self, obstacle_id: str) -> None:
        with self.lock:
            if obstacle_id not in self.obstacles:
                raise UnknownIdError(f"no obstacle {obstacle_id!r}; obstacles: {', '.join(self.obstacles) or 'none'}")
            for table in (self.obstacles, self.obstacle_specs, self.obstacle_moved):
                table.pop(obstacle_id, None)
            self.version += 1
            self._edited()

    def _put_obstacle(self, checked: dict) -> None:
        self.obstacle_specs[checked["id"]] = checked
        self.obstacles[checked["id"]] = Obstacle.from_dict(checked)
        self.version += 1

    def _current_obstacle(self, obstacle_id: str, now: float) -> Obstacle:
        obstacle = self.obstacles[obstacle_id]
        if now - self.obstacle_moved.get(obstacle_id, -np.inf) > VELOCITY_HOLD:
            obstacle.velocity = np.zeros(3)
        return obstacle
