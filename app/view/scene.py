"""The tuning app's 3D scene: the robot on its floor, the obstacles, the person and the overlays.

Rendering only: no controller logic and no GUI panels. Every position is in the robot's world
frame, the URDF root link (Baxter's ``base``), and every orientation is a unit quaternion
``wxyz`` rotating local into world axes. Each part is drawn by its own module (robot.py,
obstacles.py, human.py, overlays.py); their gizmos' drags go through :class:`app.view.gizmos.Gizmos`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import viser

from app.view.gizmos import Gizmos
from app.view.human import HumanView
from app.view.obstacles import ObstaclesView
from app.view.overlays import Overlays
from app.view.robot import RobotView
from solver.robot import RobotModel


class Scene:
    """The scene's parts on a Viser server.

    Args:
        server: Server to draw on.
        robot: The controller's robot (:class:`app.view.robot.RobotView`).
        on_obstacle_moved: Called with (obstacle id, center [m], wxyz) while the user drags an
            obstacle's gizmo.
        on_person_moved: Called with (position [m], wxyz) while the user drags the person's gizmo.
        on_gaze_turned: Called with the unit gaze direction while the user turns the head's gizmo.
        on_goal_moved: Called with (position [m], wxyz) while the user drags the goal gizmo.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        robot: RobotModel,
        on_obstacle_moved: Callable[[str, np.ndarray, np.ndarray], None],
        on_person_moved: Callable[[np.ndarray, np.ndarray], None],
        on_gaze_turned: Callable[[np.ndarray], None],
        on_goal_moved: Callable[[np.ndarray, np.ndarray], None] | None = None,
    ) -> None:
        self.gizmos = Gizmos()
        self.robot = RobotView(server, robot)
        self.ghost = RobotView(server, robot, "/ghost", ghost=True)  # the command a simulated arm lags
        lower, upper = self.robot.bounds
        # The grid is the floor the robot stands on: the lowest point of its
        # meshes (Baxter's pedestal feet, z = -0.92 m), not the world z = 0.
        server.scene.add_grid("/floor", width=6.0, height=6.0, position=(0.0, 0.0, lower[2]))
        # Initial view: from in front of the robot, a little to its left and above
        # the arms, so that the arm, its path and a person standing at its right,
        # facing it, all show side by side, the person's face in profile.
        look_at = lower + (upper - lower) * np.array([0.85, 0.3, 0.62])
        server.initial_camera.look_at = look_at
        server.initial_camera.position = look_at + np.linalg.norm(upper - lower) * np.array([0.58, 0.17, 0.27])
        self.human = HumanView(server, self.gizmos, on_person_moved, on_gaze_turned)
        self.overlays = Overlays(server, self.gizmos, on_goal_moved)
        self.obstacles = ObstaclesView(server, self.gizmos, on_obstacle_moved)
