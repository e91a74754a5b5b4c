"""The Python period: one step of the controller on the session's task and scene."""

from __future__ import annotations

import time

import numpy as np

from app.session.metrics import METRICS, PROTECTIVE_STOP
from solver.controller import FALLBACK_STATUSES
from solver.geometry import Obstacle
from solver.terms import Human, Period
from solver.trajectory import Trajectory


class SteppingMixin:
    """The period's part of :class:`app.session.Session`: what the Python loop calls."""

    def tick(self) -> None:
        """One period of the control loop: steps the session when it is playing."""
        with self.lock:
            if self.running:
                self._step()
            else:
                self._refresh_human(time.monotonic())  # a paused session still shows the stale sphere

    def _step(self) -> None:
        trajectory = self.trajectory
        if self.leg_time >= trajectory.duration - 1e-9 and self.mode == "trajectory":
            if self.loop_mode == "once":
                self.running = False
                return
            trajectory = self._reverse()
        obstacles, human = self._scene(time.monotonic())
        pace = self.last.time_scale if self.last else 1.0  # the singularity guard's (docs/method.md §11)
        period = Period(
            t=self.leg_time,
            dt=self.dt,
            duration=trajectory.duration,
            target=trajectory.sample(self.leg_time + pace * self.dt),
            references=(trajectory.sample(self.leg_time),),
            obstacles=obstacles,
            human=human,
        )
        command = self.controller.step(self.q if self.plant is None else self._read_plant(), period)
        self.last = command
        self.fallback_periods += command.status in FALLBACK_STATUSES
        self.protective_stops += command.status == PROTECTIVE_STOP
        if self.plant is None:
            self.q = self.q + self.dt * command.qd
        else:
            self._advance_plant(command.qd)  # the simulated joints, measured below
        self.leg_time = min(self.leg_time + pace * self.dt, trajectory.duration)
        self.sim_time += self.dt
        self.metrics = m = self._measure(self.q, obstacles, command)
        self._record(
            [[self.sim_time, *(np.nan if m[k] is None else m[k] for k in METRICS), command.solve_time_us]], [m["p_ee"]]
        )

    def _reverse(self) -> Trajectory:
        """The way back along the trajectory, from its start; a looping motion restarts with it."""
        self.leg_time = 0.0
        if self.motion_loops:
            self.motion_start = self.sim_time
        return self._follow(self.trajectory.reversed())

    def _scene(self, now: float) -> tuple[list[Obstacle], Human | None]:
        """The period's obstacles and person at ``now`` [s, monotonic]: moved obstacles' velocities
        lapsed, the motion advanced, a stale person among the obstacles (and no person then)."""
        obstacles = [self._current_obstacle(i, now) for i in self.obstacles]
        self._advance_motion()
        self._advance_replay(now)
        stale = self._refresh_human(now)
        human = self._controlled_human(now)
        if stale:
            obstacles += self._stale_obstacles()
        return obstacles, None if stale else human
