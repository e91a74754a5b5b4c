"""The live session: the lock, loading a scenario, control, the tuning parameters.

Everything that changes the session goes through a method of :class:`Session`, under one lock:
the control loop, the Viser callbacks (a thread pool) and the HTTP API (FastAPI's threads) all
act on the same object. Each of its other concerns is a mixin of its own module (app/session/).
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
import pinocchio as pin

from app.session.clip import ClipMixin
from app.session.compiled_bridge import CompiledBridgeMixin
from app.session.goal import GoalMixin
from app.session.human import TRACKER_NOISE, HumanMixin
from app.session.metrics import HISTORY_SECONDS, History, MetricsMixin
from app.session.obstacles import ObstaclesMixin, check_not_reserved
from app.session.plant import PlantMixin
from app.session.stepping import SteppingMixin
from app.session.views import ViewsMixin
from solver.controller import Command, Controller
from solver.errors import ScenarioError
from solver.estimate import PersonEstimate
from solver.scenario import Scenario
from solver.trajectory import Trajectory, trajectory_from_spec

LIVE_RATE = (10.0, 1000.0)  # [Hz] the rates the live loop runs (app/__main__.py's --rate)
LIVE_DT = (1 / LIVE_RATE[1], 1 / LIVE_RATE[0])  # [s] its periods
LOOP_MODES = ("back_and_forth", "once")


class Session(
    SteppingMixin,
    CompiledBridgeMixin,
    PlantMixin,
    MetricsMixin,
    ObstaclesMixin,
    HumanMixin,
    ClipMixin,
    GoalMixin,
    ViewsMixin,
):
    """The one live session the loop steps and the GUI and API edit.

    While the compiled loop drives the session (app/switching_loop.py), its periods run in the
    core's thread: :attr:`live` is that loop's mailbox, every change is written into it as it
    happens, and :meth:`housekeep` reads the periods it ran back into the state and history
    (app/session/compiled_bridge.py).

    Args:
        scenario: the scenario it starts with (robot, start, trajectory, weights, scene).
        rate: the live loop's rate [Hz] within :data:`LIVE_RATE`; None: the scenario's ``1/dt``.
        tracker_noise: the tracker noise the person's estimate assumes [m].
        plant: what the commands drive (``kinematic`` or ``mujoco``) in every scenario it loads;
            None: each scenario's own ``plant``.
    """

    def __init__(
        self,
        scenario: Scenario,
        rate: float | None = None,
        tracker_noise: float = TRACKER_NOISE,
        plant: str | None = None,
    ):
        self.lock = threading.RLock()
        self.rate = rate
        self.plant_kind = plant
        self.live = None  # the compiled loop's mailbox (solver._core.LiveLoop) while it drives the session
        self.motion_sequence = 0  # counts the motion changes written to the compiled loop
        self.trajectory_sequence = 0  # the one that last gave it a trajectory
        self.legs_seen = 0  # legs it has travelled back since, as the session has followed them
        self.on_change = lambda: None  # called after an edit that may change which loop covers the session
        self.loop_mode = "back_and_forth"
        self.version = 0  # bumped by every edit, so the viewer knows when to redraw
        self.faults = 0
        self.fallback_periods = 0  # periods since start whose status was a fallback (GET /api/health)
        self.protective_stops = 0  # periods since start whose status was protective_stop (GET /api/health)
        self.tracker_rejected = 0  # joint measurements the estimate refused since start (GET /api/health)
        self.estimate = PersonEstimate(tracker_noise)
        self.load(scenario)

    def load(self, scenario: Scenario) -> None:
        """Replaces robot, task, weights and scene with ``scenario``'s; the session plays.

        Raises:
            ScenarioError: a robot with more than one hand, ``dt`` outside the live loop's range
                :data:`LIVE_DT`, or an obstacle id starting with the reserved
                :data:`app.session.obstacles.PERSON_IDS`; the session is unchanged. (Positions were
                bounded when the scenario was validated.)
        """
        if len(scenario.robot.ee_frames) > 1:
            raise ScenarioError("robot", f"the live session drives one hand; {scenario.robot.name} runs offline only")
        low, high = LIVE_DT
        dt = 1.0 / self.rate if self.rate else scenario.dt
        if not low <= dt <= high:
            raise ScenarioError(
                "dt", f"the live loop runs periods of {low} to {high} s (got {dt}); offline runs take any"
            )
        for i, spec in enumerate(scenario.data["obstacles"]):
            check_not_reserved(spec["id"], f"obstacles[{i}].id")
        controller = Controller(scenario.robot, dt, scenario.term_values())
        with self.lock:
            self._detach()  # the compiled loop is the old robot's; the driver makes the new one's
            self.scenario = scenario
            self.robot = scenario.robot
            self.dt = dt
            self.controller = controller
            self._load_human(scenario.data["human"])
            self._load_obstacles(scenario.data["obstacles"])
            self._load_plant(scenario.data["plant"], self.plant_kind)
            self._reset_motion()
            self.running = True
        self.on_change()

    def _reset_motion(self) -> None:
        self.q = self.scenario.q0.copy()
        self.forward = trajectory_from_spec(self.robot.ee_pose(self.q), self.scenario.data["trajectory"])
        self._follow(self.forward)
        self.mode = "trajectory"
        self.goal: pin.SE3 | None = None
        self.leg_time = 0.0
        self.sim_time = 0.0
        self.history = History(int(HISTORY_SECONDS / self.dt))
        self.trail: list[np.ndarray] = []
        self.last: Command | None = None
        self.motion_start = 0.0  # the session time the motion's clock counts from
        self._advance_motion()
        self.controller.reset()
        self._rebuild_plant()
        self.metrics = self._measure(self.q)
        self.version += 1
        self._write_scene()  # the new plant with it
        self._write_motion(trajectory=True, state=True)

    def _follow(self, trajectory: Trajectory) -> Trajectory:
        """Makes ``trajectory`` the current task, with its path sampled once for the viewer."""
        self.trajectory = trajectory
        self.path = np.array([trajectory.sample(t).translation for t in np.linspace(0, trajectory.duration, 50)])
        return trajectory

    def control(self, action: str) -> None:
        """``play``, ``pause``, ``reset`` (back to the start, paused state kept) or ``step`` (one period)."""
        with self.lock:
            if action == "play":
                self.running = True
                self._write_motion()
            elif action == "pause":
                self.running = False
                if self.live is not None:  # the state returned is where it stopped
                    self._write_motion()
                    self._await_live()
            elif action == "reset":
                self._reset_motion()
            elif action == "step":
                self.running = False
                if self.live is None:
                    self._step()
                else:
                    self._write_motion(steps=1)
                    self._await_live(self.sim_time + self.dt / 2)
            else:
                raise ScenarioError("action", f"expected play, pause, reset or step, got {action!r}")

    def set_loop_mode(self, mode: str) -> None:
        if mode not in LOOP_MODES:
            raise ScenarioError("loop_mode", f"expected one of {', '.join(LOOP_MODES)}, got {mode!r}")
        with self.lock:
            self.loop_mode = mode
            if self.live is not None:
                self.live.set_loop_mode(mode == "back_and_forth")

    def fault(self, where: str) -> None:
        """Counts an unexpected error in ``where``; the session keeps its last good state."""
        with self.lock:
            self.faults += 1

    def params(self) -> dict[str, Any]:
        """The tuning parameters, keyed as a scenario's sections (docs/api.md)."""
        with self.lock:
            values = self.controller.parameters()
        top = values.pop("")
        return {**top, **values}

    def patch_params(self, updates: dict[str, Any]) -> dict[str, Any]:
        """Changes only the keys given; all or nothing (ScenarioError naming the field)."""
        by_section = {k: v for k, v in updates.items() if isinstance(v, dict)}
        top = {k: v for k, v in updates.items() if not isinstance(v, dict)}
        if top:
            by_section[""] = top
        with self.lock:
            self.controller.configure(by_section)
            self.version += 1
            self._write_parameters()
        self.on_change()
        return self.params()

    def _edited(self) -> None:
        """After an edit of the scene: the compiled loop gets it from its next period, and the
        live loop checks which loop covers the session now."""
        self._write_scene()
        self.on_change()
