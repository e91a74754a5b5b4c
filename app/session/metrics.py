"""What the session measures: the state's metrics, the plotted history and the hand's trail."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from solver.controller import Command
from solver.geometry import Obstacle, closest_gaze_point, view_angle
from solver.kinematics import KinematicState
from solver.terms.collision import robot_pairs

HISTORY_SECONDS = 60.0
TRAIL_LENGTH = 300  # EE positions kept for the trail (3 s at 100 Hz)
METRICS = (
    "manipulability_normalized",
    "gaze_distance",
    "view_angle",
    "min_obstacle_distance",
    "deviation",
    "separation",
    "protective_distance",
    "speed_scale",
)
SERIES = ("t", *METRICS, "solve_time_us")
PROTECTIVE_STOP = "protective_stop"  # the person stops the robot (speed and separation monitoring)


class History:
    """A ring buffer of the plotted series, one row per period."""

    def __init__(self, capacity: int):
        self.data = np.full((capacity, len(SERIES)), np.nan)
        self.count = 0

    def append(self, row: list[float]) -> None:
        self.data[self.count % len(self.data)] = row
        self.count += 1

    def last(self, seconds: float) -> dict[str, list]:
        """The series over the last ``seconds`` of simulated time, oldest first; NaN as None."""
        n = min(self.count, len(self.data))
        rows = np.roll(self.data, -(self.count % len(self.data)), axis=0)[-n:] if n else self.data[:0]
        if n:
            rows = rows[rows[:, 0] >= rows[-1, 0] - seconds]
        return {name: [None if np.isnan(v) else float(v) for v in rows[:, i]] for i, name in enumerate(SERIES)}


class MetricsMixin:
    """The measuring part of :class:`app.session.Session`: ``metrics``, ``history`` and ``trail``."""

    def _measure(
        self, q: np.ndarray, obstacles: list[Obstacle] | None = None, command: Command | None = None
    ) -> dict[str, Any]:
        """The state's metrics at ``q``; with the period's ``command``, what its terms measured:
        speed and separation monitoring's S and S_p (docs/method.md §10) and the speed scale.
        Without the monitoring, S is measured here, at ``q``; a stale person has none (it is an obstacle)."""
        state = KinematicState(self.robot, q)
        if obstacles is None:
            obstacles = list(self.obstacles.values())
            if self.human_stale:
                obstacles += self._stale_obstacles()
        pairs = robot_pairs(state, obstacles, np.inf) if obstacles else None
        pose, gaze_values = self._pose_now(), self.controller.terms["human"].values
        eye, gaze_direction = np.array(pose["eye"]), np.array(pose["gaze"])
        gaze = closest_gaze_point(state.p_ee, eye, gaze_direction, gaze_values["model"], gaze_values["half_angle"])
        reference = self.trajectory.sample(self.leg_time)
        watch = command.info.get("separation") if command else None  # present while monitoring runs
        if watch:
            separation = watch.distance
        elif self.human_stale:
            separation = None
        else:
            separation = float(robot_pairs(state, self._human().figure().obstacles(0.0), np.inf).distance.min())
        return {
            "p_ee": state.p_ee,
            "R_ee": state.R_ee,
            "reference": reference,
            "manipulability_normalized": state.m / self.robot.m_max,
            "gaze_distance": gaze.distance,
            "gaze_point": gaze.point,
            "min_obstacle_distance": float(pairs.distance.min()) if pairs else None,
            "deviation": float(np.linalg.norm(state.p_ee - reference.translation)),
            "view_angle": view_angle(state.p_ee, eye, gaze_direction),
            "separation": separation,
            "protective_distance": watch.protective(command.qd, self.controller.terms["ssm"].values) if watch else None,
            "speed_scale": command.time_scale if command else 1.0,
            "person_pair": (watch.pairs.p_robot[watch.closest], watch.pairs.p_obstacle[watch.closest])
            if watch
            else None,
        }

    def _record(self, rows: Iterable[list[float]], hand: Iterable[np.ndarray]) -> None:
        """Periods run: their ``rows`` of :data:`SERIES` into the history, the hand's positions
        ``hand`` [m] onto the trail (its last :data:`TRAIL_LENGTH`)."""
        for row in rows:
            self.history.append(row)
        self.trail.extend(hand)
        del self.trail[:-TRAIL_LENGTH]

    def recent(self, seconds: float) -> dict[str, list]:
        """The history's series over the last ``seconds`` [s] of simulated time (``GET /api/history``)."""
        with self.lock:
            return self.history.last(seconds)
