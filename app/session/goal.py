"""Goal mode: a straight segment from the hand's pose to a target dragged on the 3D page."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from solver.trajectory import Segment, Trajectory

GOAL_SPEED = 0.15  # [m/s] average speed of a segment replanned to a dragged goal


class GoalMixin:
    """Goal mode's part of :class:`app.session.Session`."""

    def set_goal(self, position, wxyz) -> None:
        """Goal mode: replans a straight segment from the EE's pose to the given pose."""
        goal = pin.SE3(pin.Quaternion(*wxyz).normalized().toRotationMatrix(), np.asarray(position, float))
        with self.lock:
            if self.live is not None:
                self._read_live()
            start = self.robot.ee_pose(self.q)
            distance = float(np.linalg.norm(goal.translation - start.translation))
            duration = float(np.clip(distance / GOAL_SPEED, 1.0, 10.0))
            self._follow(Trajectory([Segment(start, goal, duration)]))
            self.goal, self.mode, self.leg_time = goal, "goal", 0.0
            self.version += 1
            self._write_motion(trajectory=True)

    def leave_goal_mode(self) -> None:
        """Back to the scenario's trajectory, from its start."""
        with self.lock:
            self._reset_motion()
