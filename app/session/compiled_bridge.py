"""The compiled loop's mailbox: what the session writes to the core's loop and reads back from it.

While the compiled loop drives the session (app/switching_loop.py), its periods run in the core's
thread: :attr:`live` is that loop's mailbox (solver._core.LiveLoop), every change is written into
it as it happens, and :meth:`housekeep` reads the periods it ran back into the state and history.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from app.session.metrics import PROTECTIVE_STOP, TRAIL_LENGTH
from solver import compiled
from solver.controller import FALLBACK_STATUSES, Command
from solver.geometry import Obstacle
from solver.kinematics import KinematicState
from solver.terms import Human, Period
from solver.terms.collision import robot_pairs

FALLBACK_CODES = [k for k, name in enumerate(compiled.STATUSES) if name in FALLBACK_STATUSES]  # the core's
PROTECTIVE_CODES = [k for k, name in enumerate(compiled.STATUSES) if name == PROTECTIVE_STOP]
# The compiled loop's row columns of the history's SERIES, in its order
LIVE_SERIES = (
    "t",
    "m_ratio",
    "gaze_distance",
    "view_angle",
    "obstacle_distance",
    "deviation",
    "separation",
    "protective_distance",
    "time_scale",
    "solve_time_us",
)


class CompiledBridgeMixin:
    """The compiled loop's part of :class:`app.session.Session`."""

    def compiled_covers(self) -> bool:
        """Whether the compiled loop can run the session's periods now: the controller's
        compiled period covers its terms and the scene (solver/compiled.py ``covers_live``), and
        the core can step the plant (a kinematic one, or MuJoCo's when ``plant_available``)."""
        with self.lock:
            return self._covers(*self._scene(time.monotonic()))

    def _covers(self, obstacles: list[Obstacle], human: Human | None) -> bool:
        compiled_period = self.controller.compiled
        return (
            (self.plant is None or compiled.plant_available())
            and compiled_period is not None
            and compiled_period.covers_live(self.controller.terms, self._period_like(obstacles, human))
        )

    def _period_like(self, obstacles: list[Obstacle], human: Human | None) -> Period:
        """A period with the scene given, as the session's periods have it (for covers and the scene)."""
        pose = self.trajectory.sample(self.leg_time)
        return Period(
            t=self.leg_time,
            dt=self.dt,
            duration=self.trajectory.duration,
            target=pose,
            references=(pose,),
            obstacles=obstacles,
            human=human,
        )

    def attach(self, live) -> None:
        """Hands the session's periods to the compiled loop ``live`` (solver._core.LiveLoop, not
        running): writes the parameters, the scene and the motion, the controller's carried state with it."""
        with self.lock:
            self.live = live
            self._write_parameters()
            live.set_loop_mode(self.loop_mode == "back_and_forth")
            self._write_scene(plant=True)
            self._write_motion(trajectory=True, state=True)

    def _detach(self) -> None:
        """Takes the periods back from the compiled loop (paused, not stopped): reads what it ran
        and gives the controller the state it carries."""
        live = self.live
        if live is None:
            return
        self.motion_sequence += 1
        live.set_motion(self.motion_sequence, running=False)
        self._await_live(adopt_running=False)
        self.live = None

    def detach(self) -> None:
        """Hands the periods back to the Python loop; the core stepped its own copy of the
        simulation, so the Python loop's starts again at the arm's joints, at rest."""
        with self.lock:
            self._detach()
            if self.plant is not None:
                self._rebuild_plant()

    def housekeep(self) -> bool:
        """What is not per period, while the compiled loop runs the periods: reads the periods
        it ran into the state and history, and writes the scene as time changes it (velocities
        lapse, the motion plays, the person goes stale). Returns :meth:`compiled_covers` for
        that scene."""
        with self.lock:
            if self.live is not None:
                self._read_live()
            scene = self._scene(time.monotonic())
            self._write_scene(scene)
            return self._covers(*scene)

    def _write_parameters(self) -> None:
        if self.live is not None:
            self.live.set_parameters(compiled.core_parameters(self.controller.terms))

    def _write_scene(self, scene: tuple[list[Obstacle], Human | None] | None = None, plant: bool = False) -> None:
        """The period's obstacles and person (``scene``, else :meth:`_scene` now) as the compiled
        period sees them (solver/compiled.py): the person's parts and velocity, which the core
        sweeps for the damper and monitors. With ``plant``, or when what the simulation is made of
        changed (app/session/plant.py), or after the session rebuilt it, the plant the commands
        drive goes with them: the session's (rebuilt at the arm's joints when it changed), as the
        core's copy."""
        if self.live is None:
            return
        obstacles, human = scene or self._scene(time.monotonic())
        if self.plant is not None and self._plant_changed(*self._plant_scene()):
            self._rebuild_plant()
        plant, self.plant_fresh = plant or self.plant_fresh, False
        pose = self._pose_now()
        self.live.set_scene(
            compiled.packed(obstacles),
            compiled.parts_of(human),
            human is not None,
            np.array(pose["eye"], float) if human is None else human.eye,
            np.array(pose["gaze"], float) if human is None else human.gaze,
            compiled.measured(human),
            0.0 if human is None else human.uncertainty,
            replace_plant=plant,
            plant=compiled.compiled_plant(self.plant) if plant and self.plant is not None else None,
        )

    def _write_motion(self, trajectory: bool = False, state: bool = False, steps: int = 0) -> None:
        """Play or pause and ``steps`` single periods; with ``trajectory`` the session's trajectory
        from its leg time, with ``state`` its configuration and the controller's carried state."""
        if self.live is None:
            return
        self.motion_sequence += 1
        extra: dict[str, Any] = {}
        if trajectory:
            self.trajectory_sequence, self.legs_seen = self.motion_sequence, 0
            extra |= {
                "trajectory": compiled.compiled_trajectory(self.trajectory),
                "leg_time": self.leg_time,
                "goal_mode": self.mode == "goal",
            }
        if state:
            c = self.controller
            extra |= {
                "q": self.q,
                "previous_qd": c.previous_qd,
                "stopped_periods": c.stopped_periods,
                "latched": c.latched,
                "previous_ssm_scale": c.previous_ssm_scale,
                "protective": c.protective,
                "clear_time": c.clear_time,
                "resume_scale": c.resume_scale,
                "pace": self.last.time_scale if self.last else 1.0,
                "sim_time": self.sim_time,
            }
        self.live.set_motion(self.motion_sequence, self.running, steps, **extra)

    def _await_live(self, sim_time: float = -np.inf, timeout: float = 1.0, adopt_running: bool = True) -> None:
        """Reads the compiled loop until it has taken every change written and reached ``sim_time`` [s]."""
        end = time.monotonic() + timeout
        while not self._read_live(adopt_running) or self.sim_time < sim_time:
            if not self.live.alive or time.monotonic() > end:
                return
            time.sleep(self.dt / 4)

    def _read_live(self, adopt_running: bool = True) -> bool:
        """The periods the compiled loop ran since the last read, into the state and history;
        True when it has taken every change written. With ``adopt_running`` the session plays
        when the loop does (a loop mode ``once`` stops it at the end)."""
        rows, sequence, legs, running, _ = self.live.take_rows()
        if sequence >= self.trajectory_sequence and self.mode == "trajectory":
            while self.legs_seen < legs:
                self.legs_seen += 1
                self._reverse()
        row = compiled.live_row(self.live)
        rows = rows[
            rows[:, row.index("sequence")] >= self.trajectory_sequence
        ]  # older rows followed a replaced trajectory
        self._record(rows[:, row.indices(LIVE_SERIES)], rows[-TRAIL_LENGTH:, row.index("p_ee")])
        statuses = rows[:, row.index("status")]
        self.fallback_periods += int(np.isin(statuses, FALLBACK_CODES).sum())
        self.protective_stops += int(np.isin(statuses, PROTECTIVE_CODES).sum())
        if len(rows):
            self._absorb(rows[-1], row)
            if self.plant is not None:  # the largest contact of the periods read
                self._absorb_contact(rows[:, row.index("contact_force")], rows[:, row.index("contact_with")])
                self.q_command = rows[-1, row.index("q_command")].copy()
        if sequence == self.motion_sequence and adopt_running:
            self.running = bool(running)
        return sequence == self.motion_sequence

    def _absorb(self, values: np.ndarray, row: compiled.Layout) -> None:
        """The state after the last period the compiled loop ran: its row ``values``, of the
        columns ``row`` (core/live_loop.hpp's LiveRow)."""
        field = {name: values[row.index(name)] for name in row.fields}
        self.q, qd = field["q"].copy(), field["qd"].copy()
        self.sim_time, self.leg_time = float(field["t"]), float(field["leg_time"])
        c = self.controller
        c.previous_qd = qd
        c.stopped_periods, c.latched = int(field["stopped_periods"]), bool(field["latched"])
        c.previous_ssm_scale = float(field["ssm_scale"])
        c.protective, c.clear_time = bool(field["protective"]), float(field["clear_time"])
        c.resume_scale = float(field["resume_scale"])
        obstacles, _ = self._scene(time.monotonic())
        collision = self.controller.terms["collision"].values
        info = (
            {"pairs": robot_pairs(KinematicState(self.robot, self.q), obstacles, collision["d_i"])} if obstacles else {}
        )
        status = compiled.STATUSES[int(field["status"])]
        self.last = Command(qd, status, float(field["solve_time_us"]), None, info, float(field["time_scale"]))
        self.metrics = self._measure(self.q, obstacles, self.last)
        if not np.isnan(field["protective_distance"]):  # monitoring ran: its S and S_p, at the period's configuration
            self.metrics |= {
                "separation": float(field["separation"]),
                "protective_distance": float(field["protective_distance"]),
                "person_pair": (field["robot_point"].copy(), field["person_point"].copy()),
            }
