"""The browser view: scene, panels and live plots, redrawn from the session on their own thread.

The control loop never waits for the view: this thread copies a snapshot of the session
about 30 times a second for the robot and about 10 times a second for plots and panels.
"""

from __future__ import annotations

import logging
import threading

import numpy as np
import viser
import viser.uplot

from app.loop import ControlLoop
from app.panels import Panels
from app.scene import Scene, capsule_endpoints
from app.session import Session
from app.tune_panel import TunePanel
from app.tuning import Tuner
from solver import scenario

logger = logging.getLogger(__name__)

SCENE_HZ = 30.0
PLOT_EVERY = 3  # scene frames per plot and panel refresh (~10 Hz)
PLOT_SECONDS = 10.0
PLOTS = (
    ("manipulability_normalized", "normalised manipulability", "#d62728"),
    ("gaze_distance", "gaze distance [m]", "#1f77b4"),
    ("min_obstacle_distance", "min obstacle distance [m]", "#9467bd"),
    ("deviation", "deviation from path [m]", "#2ca02c"),
    ("solve_time_us", "period solve time [µs]", "#7f7f7f"),
)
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

    def __init__(self, server: viser.ViserServer, session: Session, loop: ControlLoop, tuner: Tuner):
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
        # The plots get their own window, docked left, so they stay in view while the
        # sliders of the main panel move.
        plots_panel = server.gui.add_panel()
        with plots_panel.add_tab("Live plots", viser.Icon.CHART_LINE):
            empty = (np.zeros(1), np.zeros(1))
            self.plots = {
                key: server.gui.add_uplot(
                    empty,
                    (viser.uplot.Series(label="t [s]"), viser.uplot.Series(label=label, stroke=color, width=2)),
                    title=label,
                    aspect=2.4,
                    scales={"x": viser.uplot.Scale(time=False)},
                )
                for key, label, color in PLOTS
            }
        plots_panel.dock_left()
        plots_panel.set_width(330)

    def _build_scene(self) -> None:
        robot = self.session.robot
        self.robot_name = robot.name
        self.scene = Scene(
            self.server, robot.urdf_path, robot.joint_names, self._obstacle_moved, self._human_moved, self._goal_moved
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

    def _human_moved(self, eye: np.ndarray, gaze: np.ndarray) -> None:
        self.panels.act(lambda: self.session.set_human(eye.tolist(), gaze.tolist()))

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
        with self.server.atomic():
            self.scene.set_robot(snap.q)
            self.scene.set_paths(snap.reference_path, snap.trail)
            self.scene.set_segments((snap.p_ee, snap.gaze_point), snap.pairs, snap.d_s, snap.d_i)
            if snap.version != self.drawn_version:
                self.scene.set_obstacles(snap.obstacles)
                self.scene.set_human(np.array(snap.human["eye"]), np.array(snap.human["gaze"]))
                self.scene.set_goal(*(snap.goal if snap.goal else (None, None)))
                self.drawn_version = snap.version
        if plots:
            self._draw_plots()
            self.panels.refresh(self.loop.stats())
            self.tune_panel.refresh()

    def _draw_plots(self) -> None:
        history = self.session.recent(PLOT_SECONDS)
        t = np.array(history["t"], float)
        if len(t) < 2:
            return
        for key, handle in self.plots.items():
            values = np.array([np.nan if v is None else v for v in history[key]], float)
            handle.data = (t, values)
