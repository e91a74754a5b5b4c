"""The browser view: scene, panels and live plots, redrawn from the session on their own thread.

The control loop never waits for the view: this thread copies a snapshot of the session
about 30 times a second for the robot and about 10 times a second for plots and panels.
"""

from __future__ import annotations

import logging
import threading

import numpy as np
import viser

from app import person_pose
from app.loop import ControlLoop
from app.session import Session
from app.switching_loop import SwitchingLoop
from app.tuning import Tuner
from app.view.obstacles import capsule_endpoints
from app.view.panels import Panels
from app.view.plots import PLOT_SECONDS, Plots
from app.view.scene import Scene
from app.view.tune_panel import TunePanel
from solver import scenario

logger = logging.getLogger(__name__)

SCENE_HZ = 30.0
PLOT_EVERY = 3  # scene frames per plot and panel refresh (~10 Hz)
NEW_OBSTACLES = {
    "sphere": {"shape": "sphere", "radius": 0.06},
    "box": {"shape": "box", "size": [0.15, 0.15, 0.15]},
}


class Viewer:
    """Viser scene, panels and plots for the live session.

    Args:
        server: a started Viser server.
        session: the live session.
        loop: the control loop (for its measured rate).
        tuner: the studies the Tune folder runs.
    """

    def __init__(self, server: viser.ViserServer, session: Session, loop: ControlLoop | SwitchingLoop, tuner: Tuner):
        self.server, self.session, self.loop = server, session, loop
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._build_scene()
        self.panels = Panels(
            server,
            session,
            scenario.shipped(),
            self._goal_mode,
            self._scene_changed,
            self._add_obstacle,
            self._remove_obstacle,
        )
        self.tune_panel = TunePanel(server, session, tuner)
        self.plots = Plots(server)

    def _build_scene(self) -> None:
        robot = self.session.robot
        self.robot_name = robot.name
        self.scene = Scene(
            self.server,
            robot,
            self._obstacle_moved,
            self._person_moved,
            self._gaze_turned,
            self._goal_moved,
        )
        self.drawn_version = -1

    def _scene_changed(self) -> None:
        if self.session.robot.name != self.robot_name:
            self.server.scene.reset()
            self._build_scene()
        self.panels.goal_mode.value = False

    # -- callbacks from the scene and panels (Viser's threads) ---------------------------

    def _obstacle_moved(self, obstacle_id: str, center: np.ndarray, wxyz: np.ndarray) -> None:
        specs = {o["id"]: o for o in self.session.obstacle_list()}
        if obstacle_id not in specs:
            return  # removed meanwhile
        spec = specs[obstacle_id]
        if spec["shape"] == "capsule":
            length = float(np.linalg.norm(np.subtract(spec["b"], spec["a"])))
            a, b = capsule_endpoints(center, wxyz, length)
            spec.update(a=a.tolist(), b=b.tolist())
        else:
            spec["center"] = center.tolist()
            if spec["shape"] == "box":
                spec["orientation"] = wxyz.tolist()
        self.panels.act(lambda: self.session.update_obstacle(obstacle_id, spec))

    def _person_moved(self, position: np.ndarray, wxyz: np.ndarray) -> None:
        """The whole person dragged (the GUI's person never goes stale: no timeout)."""
        pose = person_pose.moved(self.session.human_pose(), position, wxyz)
        self.panels.act(
            lambda: self.session.set_human(
                pose["eye"], pose["gaze"], None, pose.get("body"), pose.get("radii"), tracked=False
            )
        )

    def _gaze_turned(self, gaze: np.ndarray) -> None:
        pose = self.session.human_pose()
        self.panels.act(
            lambda: self.session.set_human(
                pose["eye"], gaze.tolist(), None, pose.get("body"), pose.get("radii"), tracked=False
            )
        )

    def _goal_moved(self, position: np.ndarray, wxyz: np.ndarray) -> None:
        self.panels.act(lambda: self.session.set_goal(position, wxyz))

    def _goal_mode(self, on: bool) -> None:
        if on:
            state = self.session.state()
            self.session.set_goal(state["ee"]["position"], state["ee"]["orientation"])
        elif self.session.mode == "goal":
            self.session.leave_goal_mode()

    def _add_obstacle(self, shape: str) -> None:
        p_ee = np.array(self.session.state()["ee"]["position"])
        self.session.add_obstacle({**NEW_OBSTACLES[shape], "center": (p_ee + [0.0, 0.0, 0.25]).tolist()})

    def _remove_obstacle(self) -> None:
        ids = [o["id"] for o in self.session.obstacle_list()]
        if ids:
            self.session.remove_obstacle(ids[-1])

    # -- the redraw thread ---------------------------------------------------------------

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="viewer", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 1.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    def _run(self) -> None:
        frame = 0
        while not self._stop.wait(1.0 / SCENE_HZ):
            try:
                self._draw(plots=frame % PLOT_EVERY == 0)
            except Exception:  # a drawing bug must not stop the view (the loop is separate anyway)
                logger.exception("redraw failed")
            frame += 1

    def _draw(self, plots: bool) -> None:
        snap = self.session.snapshot()
        if snap.robot != self.robot_name:
            return  # a scenario with another robot is being loaded; its scene comes next frame
        scene = self.scene
        with self.server.atomic():
            scene.robot.show(snap.q)
            if snap.q_command is None:
                scene.ghost.hide()
            else:
                scene.ghost.show(snap.q_command)
            scene.overlays.show_paths(snap.reference_path, snap.trail)
            scene.overlays.show_segments((snap.p_ee, snap.gaze_point), snap.pairs, snap.d_s, snap.d_i, snap.person_pair)
            eye, gaze = np.array(snap.human["eye"]), np.array(snap.human["gaze"])
            scene.human.show(person_pose.frame(snap.human), eye, gaze, snap.person, snap.human_stale)
            scene.human.show_estimate(snap.estimate, snap.estimate_arrow)
            if snap.version != self.drawn_version:
                scene.obstacles.show(snap.obstacles)
                scene.human.show_view_cone(snap.view_cone)
                scene.overlays.show_goal(*(snap.goal if snap.goal else (None, None)))
                self.drawn_version = snap.version
        if plots:
            self.plots.show(self.session.recent(PLOT_SECONDS))
            self.panels.refresh(self.loop.stats())
            self.tune_panel.refresh()
