"""What readers copy out of the session: the API's state, the viewer's snapshot, the scene as a scenario."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from app.session.metrics import METRICS
from solver.person import Capsules


def quaternion_wxyz(rotation: np.ndarray) -> list[float]:
    q = pin.Quaternion(rotation)
    return [q.w, q.x, q.y, q.z]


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
    # the commanded joints, on a simulated arm whose joints are more than GHOST_SHOWN from them
    q_command: np.ndarray | None = None


ESTIMATE_SHOWN = 0.01  # [m] the viewer draws the estimate when a joint of it is this far from the data
GHOST_SHOWN = 1e-3  # [rad] the viewer draws the commanded arm when a joint lags it by this much


class ViewsMixin:
    """The reading part of :class:`app.session.Session`."""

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
                "plant": self.plant_state(),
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
                q_command=self.q_command.copy()
                if self.plant is not None and np.abs(self.q_command - self.q).max() > GHOST_SHOWN
                else None,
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
            return {**data, **params, "human": human, "obstacles": self.obstacle_list(), "plant": dict(self.plant_spec)}
