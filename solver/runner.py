"""Offline runs of a scenario and their result files (docs/scenarios.md)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from solver import compiled as compiled_core
from solver.controller import FALLBACK_STATUSES, Controller
from solver.geometry import Obstacle, closest_gaze_point, view_angle
from solver.kinematics import KinematicState
from solver.offline_person import OfflinePerson, human_of, motion_of, sensed
from solver.plant import Contact, MujocoPlant, person_contacts
from solver.scenario import Scenario
from solver.terms import Human, Period
from solver.terms.collision import robot_pairs
from solver.terms.ssm import separation
from solver.trajectory import Trajectory, trajectory_from_spec


@dataclass
class Metrics:
    """What a result reports about one configuration, recomputed from q alone."""

    ee_position: np.ndarray
    manipulability: float
    gaze_distance: float | None
    min_obstacle_distance: float | None
    human_separation: float | None
    protective_distance: float | None
    view_angle: float | None
    human_speed: float | None


def measure(
    state: KinematicState, obstacles: list[Obstacle], human: Human | None, data: dict, qd: np.ndarray
) -> Metrics:
    """The metrics of docs/scenarios.md's result at one configuration, under the command ``qd``;
    ``data`` the validated scenario (its ``human`` and ``ssm`` sections)."""
    pairs = robot_pairs(state, obstacles, np.inf) if obstacles else None
    nearest = float(pairs.distance.min()) if pairs else None
    if human is None:
        return Metrics(state.p_ee.copy(), state.m, None, nearest, None, None, None, None)
    gaze = closest_gaze_point(state.p_ee, human.eye, human.gaze, data["human"]["model"], data["human"]["half_angle"])
    watch = separation(state, human, data["ssm"])
    protective = watch.protective(qd, data["ssm"]) if data["ssm"]["enabled"] else None
    angle = view_angle(state.p_ee, human.eye, human.gaze)
    speed = float(watch.human_speed[watch.closest])
    return Metrics(state.p_ee.copy(), state.m, gaze.distance, nearest, watch.distance, protective, angle, speed)


ROWS = (
    "t",
    "q",
    "qd",
    "ee_position",
    "ref_position",
    "ref_orientation",
    "manipulability",
    "gaze_distance",
    "min_obstacle_distance",
    "human_separation",
    "protective_distance",
    "speed_scale",
    "view_angle",
    "solve_time_us",
    "status",
)
PLANT_ROWS = ("q_command", "contact_force", "contact_with")  # on the MuJoCo plant


def run(scenario: Scenario) -> dict[str, Any]:
    """Runs ``scenario`` offline and returns its result (docs/scenarios.md).

    The whole run is compiled when the core covers it (solver/compiled.py), on the ``mujoco``
    plant too (the core steps the plant's physics between its periods); else its periods loop
    here, as the reference, each the controller's step then, with a plant, one period of the
    plant's physics (docs/method.md §15)."""
    robot, dt = scenario.robot, scenario.dt
    controller = Controller(robot, dt, scenario.term_values())
    q = scenario.q0
    # Every end effector follows the trajectory from its own start pose (docs/scenarios.md: offsets).
    starts = [pin.SE3(ee.R, ee.p) for ee in KinematicState(robot, q).end_effectors]
    trajectories = [trajectory_from_spec(start, scenario.data["trajectory"]) for start in starts]
    steps = int(round(trajectories[0].duration / dt))
    obstacles = [Obstacle.from_dict(o) for o in scenario.data["obstacles"]]
    first = _period(trajectories, 0.0, 1.0, dt, obstacles, human_of(scenario))
    kinematic = scenario.data["plant"]["kind"] == "kinematic"
    compiled = controller.compiled is not None and not sensed(scenario)
    if (
        compiled
        and (kinematic or compiled_core.plant_available())
        and controller.compiled.covers_run(controller.terms, first)
    ):
        rows, hessian_clipped = _compiled_rows(scenario, controller, q, trajectories, steps, first)
    else:
        rows, hessian_clipped = _python_rows(scenario, controller, q, trajectories, steps, obstacles)
    return _result(scenario, rows, hessian_clipped)


def _period(
    trajectories: list[Trajectory], clock: float, pace: float, dt: float, obstacles: list[Obstacle], human: Human | None
) -> Period:
    """The period at the trajectories' own ``clock`` that advances it by ``pace``·``dt``: r(t + T)
    of every end effector at clock + pace·dt, r(t) at clock."""
    trajectory, *others = trajectories
    step_to = clock + pace * dt
    return Period(
        t=clock,
        dt=dt,
        duration=trajectory.duration,
        target=trajectory.sample(step_to),
        obstacles=obstacles,
        human=human,
        other_targets=tuple(other.sample(step_to) for other in others),
        references=tuple(t.sample(clock) for t in trajectories),
    )


def _compiled_rows(
    scenario: Scenario, controller: Controller, q, trajectories, steps: int, first: Period
) -> tuple[dict[str, list], int]:
    """The rows of the run compiled as a whole (core/run.hpp), as lists; the person moved as
    human_of moves them, on the scenario's plant."""
    plant = _plant(scenario, q, first.obstacles, OfflinePerson(scenario) if first.human is not None else None)
    arrays = controller.compiled.run(controller, q, trajectories, steps, first, motion_of(scenario), plant)
    absent = set() if scenario.data["ssm"]["enabled"] else {"protective_distance"}
    if first.human is None:
        absent |= {"gaze_distance", "human_separation", "protective_distance", "view_angle"}
    if not first.obstacles:
        absent.add("min_obstacle_distance")
    rows: dict[str, list] = {}
    for key in ROWS + (PLANT_ROWS if plant is not None else ()):
        if key in ("status", "contact_with"):
            rows[key] = arrays[key]
        elif key in absent:
            rows[key] = [None] * (steps + 1)
        else:
            rows[key] = arrays[key].tolist()
    return rows, arrays["hessian_clipped_periods"]


def _plant(scenario: Scenario, q, obstacles: list[Obstacle], person: OfflinePerson | None) -> MujocoPlant | None:
    """The scenario's MuJoCo plant at rest at ``q`` among ``obstacles``, the true person's parts
    moving in it; None on the kinematic plant."""
    if scenario.data["plant"]["kind"] != "mujoco":
        return None
    parts = None if person is None else lambda t: person.true(t).figure().capsules()
    return MujocoPlant(scenario.robot, q, scenario.dt, scenario.data["plant"], obstacles, parts)


def _python_rows(
    scenario: Scenario, controller: Controller, q, trajectories, steps: int, obstacles: list[Obstacle]
) -> tuple[dict[str, list], int]:
    """The rows of the run, period by period: the reference. The controller sees the person the
    sensor shows it; the metrics measure the true person (docs/scenarios.md)."""
    robot, dt = scenario.robot, scenario.dt
    trajectory = trajectories[0]
    rows: dict[str, list] = {k: [] for k in ROWS}
    person = OfflinePerson(scenario) if human_of(scenario) is not None else None
    if person is not None and sensed(scenario):
        rows |= {"human_speed_estimated": [], "human_speed_true": []}
    plant = _plant(scenario, q, obstacles, person)
    if plant is not None:
        rows |= {key: [] for key in PLANT_ROWS}
        q = plant.read()
    hessian_clipped = 0
    # The trajectory's own clock: it runs at the pace the singularity guard and speed and
    # separation monitoring allow (1 unless the arm nears a singularity or the person), so
    # ref_position[k] is the pose the controller followed. The person moves in real time.
    clock, pace = 0.0, 1.0
    for k in range(steps + 1):
        t = k * dt
        reference = trajectory.sample(clock)
        human = None if person is None else person.true(t)
        seen = None if person is None else person.seen(t, human)
        if k < steps:
            # On a plant the controller works from the joints estimated from the readings and
            # predicted by the commands still on their way (docs/method.md §15).
            q_now = q if plant is None else plant.controller_joints(q)
            command = controller.step(q_now, _period(trajectories, clock, pace, dt, obstacles, seen))
            clock, pace = clock + pace * dt, command.time_scale
            # With a plant the result's metrics are those of the joints read, not of the prediction.
            state, qd = (command.state if plant is None else KinematicState(robot, q)), command.qd
            hessian_clipped += command.info.get("hessian_clipped", 0) > 0
            rows["solve_time_us"].append(command.solve_time_us)
            rows["status"].append(command.status)
            rows["speed_scale"].append(command.time_scale)
        else:
            state, qd = KinematicState(robot, q), np.zeros(robot.nv)
        metrics = measure(state, obstacles, human, scenario.data, qd)
        quaternion = pin.Quaternion(reference.rotation)
        if plant is not None:  # the command drives the plant for one period
            rows["q_command"].append(plant.q_command.tolist())
            contact = plant.advance(qd) if k < steps else Contact()
            rows["contact_force"].append(contact.force)
            rows["contact_with"].append(contact.touched)
        rows["t"].append(t)
        rows["q"].append(q.tolist())
        rows["qd"].append(qd.tolist())
        rows["ee_position"].append(metrics.ee_position.tolist())
        rows["ref_position"].append(reference.translation.tolist())
        rows["ref_orientation"].append([quaternion.w, quaternion.x, quaternion.y, quaternion.z])
        rows["manipulability"].append(metrics.manipulability)
        rows["gaze_distance"].append(metrics.gaze_distance)
        rows["min_obstacle_distance"].append(metrics.min_obstacle_distance)
        rows["human_separation"].append(metrics.human_separation)
        rows["protective_distance"].append(metrics.protective_distance)
        rows["view_angle"].append(metrics.view_angle)
        if "human_speed_true" in rows:
            rows["human_speed_true"].append(metrics.human_speed)
            rows["human_speed_estimated"].append(float(_closest_speed(state, seen, scenario.data["ssm"])))
        q = q + dt * qd if plant is None else plant.read()
        obstacles = [o.moved(dt) if o.velocity.any() else o for o in obstacles]
    return rows, hessian_clipped


def _closest_speed(state: KinematicState, human: Human, values: dict) -> float:
    """v_h of ``human`` at the robot's closest pair at ``state`` [m/s] (docs/method.md §10)."""
    watch = separation(state, human, values)
    return watch.human_speed[watch.closest]


def _result(scenario: Scenario, rows: dict[str, list], hessian_clipped: int) -> dict[str, Any]:
    robot = scenario.robot
    # The result's per-period rows have N+1 entries; the last period solves nothing.
    rows["solve_time_us"].append(0.0)
    rows["status"].append("ok")
    rows["speed_scale"].append(None)
    m = np.array(rows["manipulability"])
    errors = np.linalg.norm(np.array(rows["ee_position"]) - np.array(rows["ref_position"]), axis=1)
    gaze = [g for g in rows["gaze_distance"] if g is not None]
    distances = [d for d in rows["min_obstacle_distance"] if d is not None]
    separations = [d for d in rows["human_separation"] if d is not None]
    summary = {
        "mean_manipulability_normalized": float(np.mean(m) / robot.m_max),
        "max_position_error": float(errors.max()),
        "final_position_error": float(errors[-1]),
        "min_obstacle_distance": float(min(distances)) if distances else None,
        "mean_gaze_distance": float(np.mean(gaze)) if gaze else None,
        "fallbacks": sum(s in FALLBACK_STATUSES for s in rows["status"]),
        "guard_periods": sum(s.startswith("singularity") for s in rows["status"]),
        "ssm_periods": sum(s.startswith("ssm") for s in rows["status"]),
        "protective_stops": sum(s == "protective_stop" for s in rows["status"]),
        "min_human_separation": float(min(separations)) if separations else None,
        "median_solve_time_us": float(np.median(rows["solve_time_us"][:-1])) if len(rows["t"]) > 1 else 0.0,
        "hessian_clipped_periods": hessian_clipped,
    }
    if "contact_force" in rows:
        summary |= person_contacts(rows["contact_force"], rows["contact_with"])
    return {
        "scenario": scenario.name,
        "robot": robot.name,
        "urdf": robot.urdf_label,
        "joint_names": robot.joint_names,
        "ee_frame": robot.ee_frame,
        "m_max": robot.m_max,
        **rows,
        "manipulability_normalized": (m / robot.m_max).tolist(),
        "summary": summary,
    }


def plot(result: dict[str, Any], path: Path) -> None:
    """Saves the papers' kind of figure: normalised manipulability, gaze distance, minimum
    obstacle distance and deviation from the path, against time; with speed and separation
    monitoring also the separation S with S_p, and the speed scale (docs/method.md §10)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.array(result["t"])
    deviation = np.linalg.norm(np.array(result["ee_position"]) - np.array(result["ref_position"]), axis=1)
    panels = [
        ("normalised manipulability m/m_max", {"": result["manipulability_normalized"]}),
        ("gaze distance d_h [m]", {"": result["gaze_distance"]}),
        ("min obstacle distance [m]", {"": result["min_obstacle_distance"]}),
        ("deviation from path [m]", {"": deviation}),
    ]
    if any(v is not None for v in result["protective_distance"]):
        separation = {"separation S": result["human_separation"], "protective S_p": result["protective_distance"]}
        panels += [("robot–person distance [m]", separation), ("speed scale", {"": result["speed_scale"]})]
    figure, axes = plt.subplots(len(panels), 1, figsize=(7, 1.3 + 1.7 * len(panels)), sharex=True)
    for axis, (label, lines) in zip(axes, panels):
        series = {name: np.array([np.nan if v is None else v for v in values], float) for name, values in lines.items()}
        if all(np.all(np.isnan(values)) for values in series.values()):
            axis.text(0.5, 0.5, "not in this scenario", ha="center", va="center", transform=axis.transAxes)
        for name, values in series.items():
            if not np.all(np.isnan(values)):
                axis.plot(t, values, label=name or None)
        if len(series) > 1:
            axis.legend(fontsize=7, loc="upper right")
        axis.set_ylabel(label, fontsize=8)
        axis.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    fallbacks = result["summary"]["fallbacks"]
    figure.suptitle(f"{result['scenario']} ({result['robot']}), {fallbacks} fallback periods", fontsize=10)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
