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

from app import person
from app.compiled_loop import LiveLoop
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
PLOTS = (  # title, then (series of GET /api/history, label, colour) per line
    ("normalised manipulability", (("manipulability_normalized", "m / m_max", "#d62728"),)),
    ("gaze distance [m]", (("gaze_distance", "d_h", "#1f77b4"),)),
    ("min obstacle distance [m]", (("min_obstacle_distance", "d", "#9467bd"),)),
    (
        "separation S vs S_p [m]",
        (("separation", "S", "#ff7f0e"), ("protective_distance", "S_p", "#8c564b")),
    ),
    ("speed scale", (("speed_scale", "s", "#17becf"),)),
    ("deviation from path [m]", (("deviation", "e", "#2ca02c"),)),
    ("period solve time [µs]", (("solve_time_us", "µs", "#7f7f7f"),)),
)
NEW_OBSTACLES = {
    "sphere": {"shape": "sphere", "radius": 0.06},
    "box": {"shape": "box", "size": [0.15, 0.15, 0.15]},
}


def value_scale(lines: np.ndarray) -> viser.uplot.Scale:
    """A fixed value axis over the finite values of ``lines``, from 0 (or below, to the lowest)
    to the next step of the leading digit above the highest: it changes only when the values
    cross a step, and NaN values are gaps in it."""
    finite = lines[np.isfinite(lines)]
    low, high = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    step = 10.0 ** np.floor(np.log10(max(high, low, 1e-3) - min(low, 0.0)))
    top = float(np.ceil(1.05 * high / step) * step) if high > 0 else step
    bottom = min(0.0, float(np.floor(low / step) * step))
    return viser.uplot.Scale(auto=False, range=(round(bottom, 9), round(top, 9)))


class Viewer:
    """Viser scene, panels and plots for the live session.

    Args:
        server: a started Viser server.
        session: the live session.
        loop: the control loop (for its measured rate).
        tuner: the studies the Tune folder runs.
    """

    def __init__(self, server: viser.ViserServer, session: Session, loop: ControlLoop | LiveLoop, tuner: Tuner):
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
            self.plots = [
                (
                    tuple(key for key, _, _ in lines),
                    server.gui.add_uplot(
                        (np.zeros(1),) * (1 + len(lines)),
                        (
                            viser.uplot.Series(label="t [s]"),
                            *(viser.uplot.Series(label=label, stroke=color, width=2) for _, label, color in lines),
                        ),
                        title=title,
                        aspect=2.8,
                        scales={"x": viser.uplot.Scale(time=False)},
                    ),
                )
                for title, lines in PLOTS
            ]
        plots_panel.dock_left()
        plots_panel.set_width(330)

    def _build_scene(self) -> None:
        robot = self.session.robot
        self.robot_name = robot.name
        self.scene = Scene(
            self.server,
            robot.urdf_path,
            robot.joint_names,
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
        pose = person.moved(self.session.human_pose(), position, wxyz)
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
        with self.server.atomic():
            self.scene.set_robot(snap.q)
            self.scene.set_paths(snap.reference_path, snap.trail)
            self.scene.set_segments((snap.p_ee, snap.gaze_point), snap.pairs, snap.d_s, snap.d_i, snap.person_pair)
            eye, gaze = np.array(snap.human["eye"]), np.array(snap.human["gaze"])
            self.scene.set_person(person.frame(snap.human), eye, gaze, snap.person, snap.human_stale)
            self.scene.set_estimate(snap.estimate, snap.estimate_arrow)
            if snap.version != self.drawn_version:
                self.scene.set_obstacles(snap.obstacles)
                self.scene.set_view_cone(snap.view_cone)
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
        for keys, handle in self.plots:
            lines = np.array([[np.nan if v is None else v for v in history[k]] for k in keys], float)
            # uPlot scales no axis over a series with NaN in it, nor ever again over empty data: the
            # times without a value are left out, unless no time has one (a blank plot, its time axis
            # kept); a plot of several lines, one of which may have no value (S_p without monitoring)
            # while another has, gets its value axis from here instead (see value_scale)
            shown = ~np.isnan(lines).all(axis=0)
            if not shown.any():
                shown[:] = True
            if len(keys) > 1:
                scales = {"x": viser.uplot.Scale(time=False), "y": value_scale(lines)}
                if handle.scales != scales:
                    handle.scales = scales  # rarely: the axis moves in steps
            handle.data = (t[shown], *lines[:, shown])
