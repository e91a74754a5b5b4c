"""The live session: one robot, its task, the scene and the tuning parameters (docs/api.md).

Everything that changes the session goes through a method here, under one lock: the
control loop, the Viser callbacks (a thread pool) and the HTTP API (FastAPI's threads)
all act on the same object. No UI imports.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from app import person
from solver import compiled
from solver.controller import FALLBACK_STATUSES, Command, Controller
from solver.errors import ScenarioError, UnknownIdError
from solver.estimate import Estimate, PersonEstimate
from solver.geometry import Obstacle, closest_gaze_point, view_angle
from solver.kinematics import KinematicState
from solver.person import Body, Capsules, Motion
from solver.recording import Recording, load_clip
from solver.scenario import (
    Scenario,
    validate_body,
    validate_gaze_pose,
    validate_motion,
    validate_obstacle,
    validate_radii,
)
from solver.terms import Human, Period
from solver.terms.obstacles import robot_pairs
from solver.trajectory import Segment, Trajectory, trajectory_from_spec

HISTORY_SECONDS = 60.0
TRAIL_LENGTH = 300  # EE positions kept for the trail (3 s at 100 Hz)
GOAL_SPEED = 0.15  # [m/s] average speed of a segment replanned to a dragged goal
VELOCITY_HOLD = 0.15  # [s] a moved obstacle's estimated velocity lapses after this
# [m] the tracker's noise per coordinate the person's estimate assumes: assuming more noise than
# the tracker has costs little (1 cm of noise told 3 cm: a standing person reads 0.026 m/s at the
# 95th percentile, a walk 0.95–1.24 m/s 0.3 s after it starts), assuming less is ruinous (2 cm
# told 1 cm: 3 m/s for a person standing still), so the default is a poor tracker's 3 cm.
TRACKER_NOISE = 0.03
PREDICT_HOLD = 0.5  # [s] the estimate is predicted at most this far past its newest data, then held there
CLOCK_SKEW = 10.0  # [s] a tracker's `t` this close to the app's Unix time is taken as Unix time
REPLAY_RATE = 30.0  # [Hz] a built-in clip played in the Person folder feeds the estimate this often
MAX_ESTIMATED_SPEED = 2.0  # [m/s] bound on an estimated velocity
DEFAULT_HUMAN = {"eye": [1.2, -0.9, 0.6], "gaze": [-1.0, 0.6, -0.6]}
PERSON_IDS = "person."  # the person's parts as obstacles: person.head, person.torso, …; reserved
LIVE_RATE = (10.0, 1000.0)  # [Hz] the rates the live loop runs (app/__main__.py's --rate)
LIVE_DT = (1 / LIVE_RATE[1], 1 / LIVE_RATE[0])  # [s] its periods
LOOP_MODES = ("back_and_forth", "once")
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
FALLBACK_CODES = [k for k, name in enumerate(compiled.STATUSES) if name in FALLBACK_STATUSES]  # the core's
PROTECTIVE_STOP = "protective_stop"  # the person stops the robot (speed and separation monitoring)
PROTECTIVE_CODES = [k for k, name in enumerate(compiled.STATUSES) if name == PROTECTIVE_STOP]


def quaternion_wxyz(rotation: np.ndarray) -> list[float]:
    q = pin.Quaternion(rotation)
    return [q.w, q.x, q.y, q.z]


def estimated_velocity(moved: np.ndarray, since: float | None, now: float, dt: float) -> np.ndarray | None:
    """The velocity [m/s] of something moved by ``moved`` [m] since its previous move at
    ``since`` [s, monotonic]: None when there was none within :data:`VELOCITY_HOLD`; its speed at
    most :data:`MAX_ESTIMATED_SPEED`, and moves closer than a period ``dt`` count as ``dt`` apart."""
    if since is None or now - since >= VELOCITY_HOLD:
        return None
    velocity = moved / max(now - since, dt)
    speed = float(np.linalg.norm(velocity))
    return velocity * min(1.0, MAX_ESTIMATED_SPEED / speed) if speed > 0 else velocity


def _check_not_reserved(obstacle_id: str, field: str) -> None:
    if obstacle_id.startswith(PERSON_IDS):
        raise ScenarioError(field, f"ids starting with {PERSON_IDS!r} are reserved for the person's parts")


def _centre_shift(before: dict, after: dict) -> np.ndarray:
    """How far the person moved between two poses [m]: the mean of the joints both bodies have,
    else the eyes."""
    shared = [name for name in after.get("body", {}) if name in before.get("body", {})]
    if shared:
        return np.mean([np.subtract(after["body"][n], before["body"][n]) for n in shared], axis=0)
    return np.subtract(after["eye"], before["eye"])


def _shifted(pose: dict, offset: np.ndarray) -> dict:
    """The pose translated by ``offset`` [m] (eyes and joints)."""
    out = {**pose, "eye": np.add(pose["eye"], offset).tolist()}
    if "body" in pose:
        out["body"] = {name: np.add(p, offset).tolist() for name, p in pose["body"].items()}
    return out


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


@dataclass
class Snapshot:
    """What the viewer draws, copied out under the lock."""

    robot: str
    q: np.ndarray
    p_ee: np.ndarray
    reference_path: np.ndarray
    trail: np.ndarray
    obstacles: list[dict]
    human: dict
    person: Capsules
    view_cone: float | None  # the cone's half-angle [degrees] when the gaze model is the view cone
    gaze_point: np.ndarray | None
    pairs: list[tuple[np.ndarray, np.ndarray, float]]
    person_pair: tuple[np.ndarray, np.ndarray, float, float] | None  # the closest robot and person points, S, S_p
    d_s: float
    d_i: float
    goal: tuple[np.ndarray, np.ndarray] | None
    status: str
    version: int
    human_stale: bool = False  # the person's data timed out: the whole body is a keep-out volume
    # the estimate the controller sees, when it is more than ESTIMATE_SHOWN from the data: its
    # parts and a velocity arrow (from the pelvis, else the head [m], and the velocity [m/s])
    estimate: Capsules | None = None
    estimate_arrow: tuple[np.ndarray, np.ndarray] | None = None


ESTIMATE_SHOWN = 0.01  # [m] the viewer draws the estimate when a joint of it is this far from the data


class Session:
    """The one live session the loop steps and the GUI and API edit.

    While the compiled loop drives the session (app/compiled_loop.py), its periods run in the
    core's thread: :attr:`live` is that loop's mailbox, every change is written into it as it
    happens, and :meth:`housekeep` reads the periods it ran back into the state and history.

    Args:
        scenario: the scenario it starts with (robot, start, trajectory, weights, scene).
        rate: the live loop's rate [Hz] within :data:`LIVE_RATE`; None: the scenario's ``1/dt``.
    """

    def __init__(self, scenario: Scenario, rate: float | None = None, tracker_noise: float = TRACKER_NOISE):
        self.lock = threading.RLock()
        self.rate = rate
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

    # -- loading and control -------------------------------------------------------------

    def load(self, scenario: Scenario) -> None:
        """Replaces robot, task, weights and scene with ``scenario``'s; the session plays.

        Raises:
            ScenarioError: a robot with more than one hand, ``dt`` outside the live loop's range
                :data:`LIVE_DT`, or an obstacle id starting with the reserved :data:`PERSON_IDS`;
                the session is unchanged. (Positions were bounded when the scenario was validated.)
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
            _check_not_reserved(spec["id"], f"obstacles[{i}].id")
        controller = Controller(scenario.robot, dt, scenario.term_values())
        with self.lock:
            self._detach()  # the compiled loop is the old robot's; the driver makes the new one's
            self.scenario = scenario
            self.robot = scenario.robot
            self.dt = dt
            self.controller = controller
            human = scenario.data["human"]
            # the person as last set (a motion's start while one plays); the motion moves it by person_offset
            self.human = {
                "eye": list(human.get("eye", DEFAULT_HUMAN["eye"])),
                "gaze": list(human.get("gaze", DEFAULT_HUMAN["gaze"])),
                **{key: dict(human[key]) for key in ("body", "radii") if key in human},
            }
            self.human_updated = time.monotonic()
            self.human_timeout: float | None = None
            self.human_stale = False
            self.replay: dict | None = None  # a built-in clip playing (play_clip)
            self._restart_estimate()
            # a scenario's motion plays on the session's clock from each leg's start, looping with the trajectory
            self.motion = Motion(tuple(human["motion"])) if "motion" in human else None
            self.motion_loops = True
            self.person_offset = np.zeros(3)
            self.obstacles: dict[str, Obstacle] = {}
            self.obstacle_specs: dict[str, dict] = {}
            self.obstacle_moved: dict[str, float] = {}
            for spec in scenario.data["obstacles"]:
                self._put_obstacle(spec)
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
        self.metrics = self._measure(self.q)
        self.version += 1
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

    # -- the period ----------------------------------------------------------------------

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
        pace = self.last.time_scale if self.last else 1.0  # the singularity guard's (docs/method.md §10)
        period = Period(
            t=self.leg_time,
            dt=self.dt,
            duration=trajectory.duration,
            target=trajectory.sample(self.leg_time + pace * self.dt),
            references=(trajectory.sample(self.leg_time),),
            obstacles=obstacles,
            human=human,
        )
        command = self.controller.step(self.q, period)
        self.last = command
        self.fallback_periods += command.status in FALLBACK_STATUSES
        self.protective_stops += command.status == PROTECTIVE_STOP
        self.q = self.q + self.dt * command.qd
        self.leg_time = min(self.leg_time + pace * self.dt, trajectory.duration)
        self.sim_time += self.dt
        self.metrics = self._measure(self.q, obstacles, command)
        self.trail.append(self.metrics["p_ee"])
        del self.trail[:-TRAIL_LENGTH]
        m = self.metrics
        self.history.append(
            [self.sim_time, *(np.nan if m[k] is None else m[k] for k in METRICS), command.solve_time_us]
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

    # -- the compiled loop (app/compiled_loop.py) ----------------------------------------

    def compiled_covers(self) -> bool:
        """Whether the compiled loop can run the session's periods now: the controller's
        compiled period covers its terms and the scene (solver/compiled.py ``covers_live``)."""
        with self.lock:
            return self._covers(*self._scene(time.monotonic()))

    def _covers(self, obstacles: list[Obstacle], human: Human | None) -> bool:
        compiled_period = self.controller.compiled
        return compiled_period is not None and compiled_period.covers_live(
            self.controller.terms, self._period_like(obstacles, human)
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
            self._write_scene()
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
        with self.lock:
            self._detach()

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
            self.live.set_parameters(
                {s: t.values for s, t in self.controller.terms.items() if type(t) in compiled.COMPILED_TERMS}
            )

    def _write_scene(self, scene: tuple[list[Obstacle], Human | None] | None = None) -> None:
        """The period's obstacles and person (``scene``, else :meth:`_scene` now) as the compiled
        period sees them (solver/compiled.py): the person's parts and velocity, which the core
        sweeps for the damper and monitors."""
        if self.live is None:
            return
        obstacles, human = scene or self._scene(time.monotonic())
        pose = self._pose_now()
        self.live.set_scene(
            compiled.packed(obstacles),
            np.zeros((0, compiled.PART_VALUES)) if human is None else compiled.parts_of(human),
            human is not None,
            np.array(pose["eye"], float) if human is None else human.eye,
            np.array(pose["gaze"], float) if human is None else human.gaze,
            compiled.measured(human),
            0.0 if human is None else human.uncertainty,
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
        row = compiled.LiveRow
        rows = rows[rows[:, row.sequence] >= self.trajectory_sequence]  # older rows followed a replaced trajectory
        for values in rows:
            self.history.append(
                [values[row.t], *values[row.metrics], values[row.time_scale], values[row.solve_time_us]]
            )
        self.fallback_periods += int(np.isin(rows[:, row.status], FALLBACK_CODES).sum())
        self.protective_stops += int(np.isin(rows[:, row.status], PROTECTIVE_CODES).sum())
        if len(rows):
            self.trail.extend(rows[-TRAIL_LENGTH:, row.p_ee])
            del self.trail[:-TRAIL_LENGTH]
            self._absorb(rows[-1])
        if sequence == self.motion_sequence and adopt_running:
            self.running = bool(running)
        return sequence == self.motion_sequence

    def _absorb(self, values: np.ndarray) -> None:
        """The state after the last period the compiled loop ran (core/live_loop.hpp's LiveRow)."""
        row, n = compiled.LiveRow, self.robot.nv
        self.q, qd = values[row.q(n)].copy(), values[row.qd(n)].copy()
        self.sim_time, self.leg_time = float(values[row.t]), float(values[row.leg_time])
        self.controller.previous_qd = qd
        self.controller.stopped_periods, self.controller.latched = int(values[row.stopped]), bool(values[row.latched])
        self.controller.previous_ssm_scale = float(values[row.ssm_scale])
        protective, clear_time, resume_scale = values[row.protective_stop]
        self.controller.protective, self.controller.clear_time = bool(protective), float(clear_time)
        self.controller.resume_scale = float(resume_scale)
        obstacles, _ = self._scene(time.monotonic())
        collision = self.controller.terms["collision"].values
        info = (
            {"pairs": robot_pairs(KinematicState(self.robot, self.q), obstacles, collision["d_i"])} if obstacles else {}
        )
        status = compiled.STATUSES[int(values[row.status])]
        self.last = Command(qd, status, float(values[row.solve_time_us]), None, info, float(values[row.time_scale]))
        self.metrics = self._measure(self.q, obstacles, self.last)
        if not np.isnan(values[row.protective]):  # monitoring ran: its S and S_p, at the period's configuration
            pair = values[row.person_pair]
            self.metrics |= {
                "separation": float(values[row.separation]),
                "protective_distance": float(values[row.protective]),
                "person_pair": (pair[:3].copy(), pair[3:].copy()),
            }

    def fault(self, where: str) -> None:
        """Counts an unexpected error in ``where``; the session keeps its last good state."""
        with self.lock:
            self.faults += 1

    def _current_obstacle(self, obstacle_id: str, now: float) -> Obstacle:
        obstacle = self.obstacles[obstacle_id]
        if now - self.obstacle_moved.get(obstacle_id, -np.inf) > VELOCITY_HOLD:
            obstacle.velocity = np.zeros(3)
        return obstacle

    def _measure(
        self, q: np.ndarray, obstacles: list[Obstacle] | None = None, command: Command | None = None
    ) -> dict[str, Any]:
        """The state's metrics at ``q``; with the period's ``command``, what its terms measured:
        speed and separation monitoring's S and S_p (docs/method.md §12) and the speed scale.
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

    # -- parameters ----------------------------------------------------------------------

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

    def as_scenario(self) -> dict[str, Any]:
        """The live scene as a scenario (docs/scenarios.md): its trajectory and start, today's
        weights, obstacles and person; what the Tune panel studies offline."""
        with self.lock:
            data = {k: v for k, v in self.scenario.data.items() if k not in ("obstacles", "human")}
            params = self.params()
            if self.motion is not None:  # the person where the motion starts, and the motion
                pose = {**self.human, "motion": [dict(e) for e in self.motion.entries]}
            else:
                pose = self._pose_now()
            human = {**params.pop("human"), **pose}
            return {**data, **params, "human": human, "obstacles": self.obstacle_list()}

    # -- obstacles -----------------------------------------------------------------------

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
            _check_not_reserved(checked["id"], "obstacle.id")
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

    def _edited(self) -> None:
        """After an edit of the scene: the compiled loop gets it from its next period, and the
        live loop checks which loop covers the session now."""
        self._write_scene()
        self.on_change()

    def _put_obstacle(self, checked: dict) -> None:
        self.obstacle_specs[checked["id"]] = checked
        self.obstacles[checked["id"]] = Obstacle.from_dict(checked)
        self.version += 1

    # -- the human -----------------------------------------------------------------------

    def human_pose(self) -> dict:
        """The person as it is now: ``eye``, ``gaze``, ``body`` and ``radii`` when given, and
        ``timeout`` [s] when the tracker gave one (docs/api.md)."""
        with self.lock:
            pose = self._pose_now()
            if self.human_timeout is not None:
                pose["timeout"] = self.human_timeout
            return pose

    def human_data(self) -> dict:
        """``GET /api/human``: :meth:`human_pose` (the data as last given) and, while tracker data
        feeds it, ``estimate``: what the controller sees (:meth:`solver.estimate.Estimate.as_dict`,
        ``uncertainty`` [m]), with ``rejected`` (reason → joint measurements refused since the
        estimate restarted) and ``refused`` (joint → reason, of the last update that refused any)."""
        with self.lock:
            pose = self.human_pose()
            estimate = self._estimate_now(time.monotonic())
            if estimate is not None:
                pose["estimate"] = {
                    **estimate.as_dict(),
                    "uncertainty": estimate.uncertainty,
                    "rejected": dict(self.estimate.rejected),
                    "refused": dict(self.refused),
                }
            return pose

    def set_human(
        self, eye, gaze, timeout: float | None = None, body=None, radii=None, t=None, tracked: bool = True
    ) -> dict:
        """Puts the person's eyes [m], gaze direction (non-zero) and body; a motion or clip playing stops.

        A body from a tracker (``tracked``) feeds the person's estimate (:class:`solver.estimate.PersonEstimate`),
        which is what the controller sees: positions and velocities filtered, outliers refused. A
        person placed (not ``tracked``: the 3D page's drag) or given without a body restarts the
        estimate: the controller sees the pose as given, still.

        Args:
            eye, gaze: G1 [m] and G2 − G1.
            timeout: how long this data holds [s]. Older than that, the person is *stale*: the
                gaze term is off and the whole last known body is an obstacle (a keep-out
                volume), until fresh data comes. None (the GUI's person): it never goes stale.
            body: joint name → position [m] (:func:`solver.scenario.validate_body`), or None:
                the person is the head sphere at the eyes.
            radii: radius overrides [m] of the body's parts (:func:`solver.scenario.validate_radii`).
            t: when the data describes the person, on the tracker's clock [s] (:meth:`_data_time`);
                None: when it is received.
            tracked: tracker data (True) or a person placed (False).

        Raises:
            ScenarioError: naming the field (``human.body.wrist_left[2]``); nothing changed.
        """
        eye, gaze = validate_gaze_pose(eye, gaze)
        pose = {"eye": eye, "gaze": gaze}
        if body is not None:
            pose["body"] = validate_body(body)
        if radii is not None:
            pose["radii"] = validate_radii(radii)
        number = isinstance(timeout, (int, float)) and not isinstance(timeout, bool)
        if timeout is not None and not (number and 0 < timeout < float("inf")):
            raise ScenarioError("human.timeout", f"expected a positive number of seconds, got {timeout!r}")
        stamped = isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t)
        if t is not None and not stamped:
            raise ScenarioError("human.t", f"expected a finite time [s] on the tracker's clock, got {t!r}")
        with self.lock:
            now = time.monotonic()
            if tracked and "body" in pose:
                reasons = self.estimate.update(self._data_time(t, now), pose["body"])
                self.tracked = True
                if reasons:
                    self.refused = reasons
                    self.tracker_rejected += sum(reason != "reacquired" for reason in reasons.values())
            else:
                self._restart_estimate()
            self.human, self.motion, self.person_offset, self.replay = pose, None, np.zeros(3), None
            self.human_updated = now
            self.human_timeout = None if timeout is None else float(timeout)
            self.human_stale = False  # fresh data: the next period has the gaze term back
            self.version += 1
            self._edited()
            return self.human_pose()

    def _restart_estimate(self) -> None:
        """Forgets the tracker's data: the controller sees the person as set, until new data comes."""
        self.estimate.reset()
        self.tracked = False  # the estimate has data since it restarted
        self.refused: dict[str, str] = {}
        self.clock_offset: float | None = None  # monotonic − the tracker's clock [s], as learnt

    def _data_time(self, t: float | None, now: float) -> float:
        """The tracker's time ``t`` [s] on the session's monotonic clock (``now`` without one).

        A ``t`` within :data:`CLOCK_SKEW` of the app's Unix time is Unix time (a tracker on this
        host or an NTP-synchronised one): its latency is known and the estimate predicts over it.
        Another clock's offset is learnt as the smallest ``now − t`` seen (the fastest delivery):
        a steady latency then reads as none, only its variations show. Data from the future is
        taken as of ``now``; a clock that jumps back by more than :data:`CLOCK_SKEW` is learnt anew.
        """
        if t is None:
            return now
        unix = now - time.time()
        if abs(t + unix - now) < CLOCK_SKEW:
            return min(t + unix, now)
        gap = now - t
        if self.clock_offset is None or gap < self.clock_offset or gap > self.clock_offset + CLOCK_SKEW:
            self.clock_offset = gap
        return min(t + self.clock_offset, now)

    def _estimate_now(self, now: float) -> Estimate | None:
        """The estimate at ``now`` [s, monotonic], predicted at most :data:`PREDICT_HOLD` past its
        newest data (then held); None without tracker data since it restarted, or while a motion plays."""
        if not self.tracked or self.motion is not None:
            return None
        estimate = self.estimate.predict(now)
        if estimate is not None and estimate.age > PREDICT_HOLD:
            estimate = self.estimate.predict(now - (estimate.age - PREDICT_HOLD))
        return estimate

    def _controlled_human(self, now: float) -> Human:
        """The person the controller sees at ``now``: the estimate while tracker data feeds it
        (its joints, their velocities and its uncertainty; the eyes carried with its head), else
        the person as set, moving with the motion playing."""
        estimate = self._estimate_now(now)
        if estimate is None:
            return self._human(self._human_velocity(now))
        pose = self._pose_now()
        head = pose.get("body", {}).get("head")
        return estimate.human(np.array(pose["eye"]), np.array(pose["gaze"]), pose.get("radii"), head)

    # -- a built-in clip played in the Person folder ------------------------------------------

    def play_clip(self, name: str) -> None:
        """Plays the built-in recording ``name`` (:data:`solver.recording.CLIPS`) once from where
        the person stands, facing where they face: at :data:`REPLAY_RATE` its frames feed the
        estimate as a tracker's would (no noise, no latency); at its end the person stands at
        its last frame, placed.

        Raises:
            ScenarioError: (``human.recording.file``) an unknown clip, or one that would take the
                person out of the workspace from here; nothing changed.
        """
        track = load_clip(name)
        with self.lock:
            pose = self._pose_now()
            body = pose.get("body") or person.standing_body(pose)
            ahead = person.facing(pose)
            recording = Recording(track, offset=person.root({**pose, "body": body}), yaw=math.atan2(ahead[1], ahead[0]))
            for end in (0.0, recording.duration):
                try:
                    validate_body({k: v.tolist() for k, v in recording.joints(end).items()})
                except ScenarioError as error:
                    raise ScenarioError("human.recording.file", f"{name} would take the person {error}") from None
            # the eyes keep their place on the head: where the clip's head starts, as on the person's
            first = recording.joints(0.0)
            eye0 = first["head"] + np.subtract(pose["eye"], body["head"]) if "head" in body else np.array(pose["eye"])
            self.motion, self.person_offset = None, np.zeros(3)
            self._restart_estimate()
            self.replay = {
                "recording": recording,
                "start": time.monotonic(),
                "eye": eye0,
                "gaze": np.array(pose["gaze"], float),
                "radii": pose.get("radii"),
                "fed": -np.inf,
                "name": name,
            }
            self.human_timeout, self.human_stale = None, False
            self._advance_replay(time.monotonic())
            self._edited()

    def stop_clip(self) -> None:
        """Ends the clip playing: the person stands where it has them, placed."""
        with self.lock:
            if self.replay is not None:
                self._advance_replay(time.monotonic(), end=True)
                self._edited()

    def _advance_replay(self, now: float, end: bool = False) -> None:
        """Feeds the clip's frame at ``now`` to the estimate, at most at :data:`REPLAY_RATE`; after
        its end (or with ``end``) the person is placed at the last frame and the clip is over."""
        replay = self.replay
        if replay is None or (now - replay["fed"] < 1.0 / REPLAY_RATE and not end):
            return
        recording, elapsed = replay["recording"], now - replay["start"]
        over = end or elapsed >= recording.duration
        elapsed = min(elapsed, recording.duration)
        eye, gaze = recording.gaze_pose(elapsed, replay["eye"], replay["gaze"])
        body = {name: p.tolist() for name, p in recording.joints(elapsed).items()}
        self.human = {"eye": eye.tolist(), "gaze": gaze.tolist(), "body": body}
        if replay["radii"]:
            self.human["radii"] = replay["radii"]
        self.human_updated, replay["fed"] = now, now
        if over:
            self.replay = None
            self._restart_estimate()
        else:
            self.estimate.update(now, body)
            self.tracked = True
        self.version += 1

    def playing_clip(self) -> str | None:
        """The built-in clip playing, or None."""
        with self.lock:
            return None if self.replay is None else self.replay["name"]

    def set_body(self, on: bool) -> None:
        """Gives the person a standing body around its eyes (:func:`app.person.standing_body`), or
        takes its body away (the person is then the head sphere); a motion playing goes on."""
        with self.lock:
            if on == ("body" in self.human):
                return
            if on:
                self.human["body"] = person.standing_body(self.human)
            else:
                del self.human["body"]
            self._restart_estimate()  # a person placed, not tracked
            self.version += 1
            self._edited()

    def walk_toward_robot(self) -> None:
        """Plays :func:`app.person.walk` toward the hand, once, from the person's pose now.

        Raises:
            ScenarioError: the person is too close to the hand to walk up to it.
        """
        with self.lock:
            pose = self._pose_now()
            motion = Motion(tuple(validate_motion(person.walk(pose, self.metrics["p_ee"]))))
            self.human, self.person_offset = pose, np.zeros(3)
            self.motion, self.motion_loops, self.motion_start = motion, False, self.sim_time
            self.human_updated, self.human_timeout, self.human_stale = time.monotonic(), None, False
            self.replay = None
            self._restart_estimate()
            self.version += 1
            self._edited()

    def human_status(self) -> dict[str, Any]:
        """``stale``, ``age_s`` (since the last update [s]), ``timeout`` [s] or None, ``velocity``
        [m/s] or None (not measured: the estimate's while tracker data feeds it), ``walking`` (a
        motion plays), ``clip`` (the built-in clip playing, or None), and while stale ``obstacles``."""
        with self.lock:
            now = time.monotonic()
            velocity = self._human_velocity(now)
            status = {
                "stale": self._human_is_stale(now),
                "age_s": now - self.human_updated,
                "timeout": self.human_timeout,
                "velocity": None if velocity is None else velocity.tolist(),
                "walking": self.motion is not None,
                "clip": None if self.replay is None else self.replay["name"],
            }
            if status["stale"]:
                status["obstacles"] = [
                    {"id": o.id, "shape": "capsule", "a": o.a.tolist(), "b": o.b.tolist(), "radius": o.radius}
                    for o in self._stale_obstacles()
                ]
            return status

    def _advance_motion(self) -> None:
        """Moves the person to where the motion has it at the session's time; a motion played
        once ends after its last entry, leaving the person there."""
        if self.motion is None:
            return
        elapsed = self.sim_time - self.motion_start
        self.person_offset = self.motion.offset(elapsed)
        if not self.motion_loops and elapsed >= max(e["to"] for e in self.motion.entries):
            self.human, self.motion, self.person_offset = self._pose_now(), None, np.zeros(3)
            self.version += 1

    def _pose_now(self) -> dict:
        """The person as set, moved by the motion (a copy)."""
        return _shifted(self.human, self.person_offset)

    def _human_velocity(self, now: float) -> np.ndarray | None:
        """The motion's velocity while one plays; else the estimate's (the mean of its joints')
        while tracker data feeds it; else None (not measured)."""
        if self.motion is not None:
            return self.motion.velocity(self.sim_time - self.motion_start)
        estimate = self._estimate_now(now)
        return None if estimate is None else estimate.velocity

    def _body(self, pose: dict) -> Body | None:
        if "body" not in pose and "radii" not in pose:
            return None
        return Body.from_dict(pose.get("body", {}), pose.get("radii"))

    def _human(self, velocity: np.ndarray | None = None) -> Human:
        """The person now, with its body, moving at ``velocity`` [m/s] (None: not measured)."""
        pose = self._pose_now()
        return Human(np.array(pose["eye"]), np.array(pose["gaze"]), self._body(pose), velocity)

    def _refresh_human(self, now: float) -> bool:
        """Updates whether the person is stale; True if so."""
        stale = self._human_is_stale(now)
        if stale != self.human_stale:
            self.human_stale = stale
            self.version += 1  # the viewer draws the stale person as a keep-out volume, or stops
        return stale

    def _human_is_stale(self, now: float) -> bool:
        return self.human_timeout is not None and now - self.human_updated > self.human_timeout

    def _stale_obstacles(self) -> list[Obstacle]:
        """The whole last known person (its body and head sphere) as still obstacles."""
        return self._human().figure().obstacles(0.0)

    # -- goal mode -----------------------------------------------------------------------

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

    # -- reading -------------------------------------------------------------------------

    def state(self) -> dict[str, Any]:
        """The live state of docs/api.md's ``GET /api/state``."""
        with self.lock:
            m, last = self.metrics, self.last
            return {
                "t": self.sim_time,
                "scenario": self.scenario.name,
                "robot": self.robot.name,
                "joint_names": self.robot.joint_names,
                "q": self.q.tolist(),
                "qd": last.qd.tolist() if last else [0.0] * self.robot.nv,
                "ee": {"position": m["p_ee"].tolist(), "orientation": quaternion_wxyz(m["R_ee"])},
                "reference": {
                    "position": m["reference"].translation.tolist(),
                    "orientation": quaternion_wxyz(m["reference"].rotation),
                },
                "metrics": {k: m[k] for k in METRICS},
                "solve_time_us": last.solve_time_us if last else 0.0,
                "status": last.status if last else "ok",
                "running": self.running,
                "mode": self.mode,
                "loop_mode": self.loop_mode,
                "faults": self.faults,
                "human": self.human_status(),
            }

    def snapshot(self) -> Snapshot:
        """A copy of what the viewer draws."""
        with self.lock:
            collision, gaze = self.controller.terms["collision"].values, self.controller.terms["human"].values
            pairs = []
            if self.last is not None and "pairs" in self.last.info:
                p = self.last.info["pairs"]
                pairs = [(p.p_robot[i], p.p_obstacle[i], float(p.distance[i])) for i in range(len(p))]
            return Snapshot(
                robot=self.robot.name,
                q=self.q.copy(),
                p_ee=self.metrics["p_ee"].copy(),
                reference_path=self.path,
                trail=np.array(self.trail) if self.trail else np.zeros((0, 3)),
                obstacles=self.obstacle_list(),
                human=self.human_pose(),
                person=self._human().figure().capsules(),
                view_cone=gaze["half_angle"] if gaze["model"] == "cone" else None,
                gaze_point=self.metrics["gaze_point"].copy(),
                pairs=pairs,
                person_pair=None
                if self.metrics["person_pair"] is None
                else (*self.metrics["person_pair"], self.metrics["separation"], self.metrics["protective_distance"]),
                d_s=collision["d_s"],
                d_i=collision["d_i"],
                goal=(self.goal.translation.copy(), np.array(quaternion_wxyz(self.goal.rotation)))
                if self.goal is not None
                else None,
                status=self.last.status if self.last else "ok",
                version=self.version,
                human_stale=self.human_stale,
                **self._estimate_drawn(),
            )

    def _estimate_drawn(self) -> dict[str, Any]:
        """The snapshot's ``estimate`` and ``estimate_arrow``: set while the estimate the controller
        sees is more than :data:`ESTIMATE_SHOWN` from the data at some joint (and the person is fresh)."""
        estimate = None if self.human_stale else self._estimate_now(time.monotonic())
        if estimate is None:
            return {}
        data = self.human.get("body", {})
        apart = max(
            (float(np.linalg.norm(p - np.asarray(data[n]))) for n, p in estimate.positions.items() if n in data),
            default=0.0,
        )
        if apart <= ESTIMATE_SHOWN:
            return {}
        pose = self._pose_now()
        human = estimate.human(np.array(pose["eye"]), np.array(pose["gaze"]), pose.get("radii"), data.get("head"))
        origin = next((n for n in ("pelvis", "head") if n in estimate.positions), next(iter(estimate.positions)))
        return {
            "estimate": human.figure().capsules(),
            "estimate_arrow": (estimate.positions[origin].copy(), estimate.velocities[origin].copy()),
        }

    def recent(self, seconds: float) -> dict[str, list]:
        with self.lock:
            return self.history.last(seconds)
