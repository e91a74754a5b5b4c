"""PlaCo on the benchmark's arm and trajectory, timed per control period; run by ``python -m solver bench``.

This script runs in its own virtualenv (``.venv-peers``, set up by ``make bench``), because PlaCo
pins an older Pinocchio than the project's: it imports only PlaCo, numpy and the standard
library, never the ``solver`` package. It reads one JSON object on stdin::

    {"urdf": "/path/to/baxter.urdf",           # the URDF file
     "joints": ["right_s0", ..., "right_w2"],  # the controlled joints; every other joint is fixed at 0
     "frame": "right_gripper",                 # the tracked frame
     "q0": [0.3, -0.4, -0.8, 1.2, 0.5, 1.0, 0.0],
     "dt": 0.01,                               # the control period [s]
     "targets": [[[4x4 pose]], ...],           # the frame's target at the end of each period
     "start": [[4x4 pose]],                    # optional: the frame's pose at q0 in the caller's model
     "repeat": 1,                              # closed-loop runs of each variant, interleaved
     "manipulability_weight": 1e-3}

and prints one JSON object: PlaCo's version and, per variant (``frame``: the frame task with
joint and velocity limits; ``manipulability``: the same and PlaCo's manipulability task), the
period times [µs], their median, and the final position error [m]. Each variant runs in the two
set-ups PlaCo's users choose between: the arm's own model (the URDF with every other joint
fixed: ``frame``, ``manipulability``) and the whole robot with every other joint masked from
the solver (``frame, whole robot``, ``manipulability, whole robot``). A period is what the
caller's controller does in one: the kinematics at q, the new target, the QP solve and the
integration of its result.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
import xml.etree.ElementTree as ET
from importlib.metadata import version

import numpy as np
import placo

TASKS = ("frame", "manipulability")
WHOLE = ", whole robot"  # the set-up with the other joints masked, not fixed
VARIANTS = (*TASKS, *(task + WHOLE for task in TASKS))


def arm_urdf(path: str, joints: list[str] | None) -> str:
    """The URDF's text with no geometry and, given ``joints``, every other joint made fixed (at 0).

    A fixed joint keeps its origin, so this is the model reduced at the neutral configuration.
    The meshes are dropped: no task here needs them, and PlaCo would look for their packages.
    """
    root = ET.parse(path).getroot()
    for joint in root.iter("joint"):
        if joints is not None and joint.get("type") not in (None, "fixed") and joint.get("name") not in joints:
            joint.set("type", "fixed")
            for mimic in joint.findall("mimic"):
                joint.remove(mimic)
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for element in link.findall(tag):
                link.remove(element)
    return ET.tostring(root, encoding="unicode")


def run_variant(spec: dict, urdf: str, variant: str) -> tuple[list[float], float]:
    """One closed-loop run of ``variant`` on the model ``urdf``: the period times [µs] and the
    final position error [m]. On the whole robot every joint but the arm's is masked, at 0."""
    robot = placo.RobotWrapper(spec["urdf"], placo.Flags.ignore_collisions, urdf)
    for name, value in zip(spec["joints"], spec["q0"]):
        robot.set_joint(name, value)
    robot.update_kinematics()
    solver = placo.KinematicsSolver(robot)
    solver.mask_fbase(True)
    for name in robot.joint_names():
        if name not in spec["joints"]:
            solver.mask_dof(name)
    solver.enable_joint_limits(True)
    solver.enable_velocity_limits(True)
    solver.dt = spec["dt"]
    targets = [np.array(target, float) for target in spec["targets"]]
    frame_task = solver.add_frame_task(spec["frame"], robot.get_T_world_frame(spec["frame"]))
    frame_task.configure("frame", "soft", 1.0, 1.0)
    if variant.startswith("manipulability"):
        manipulability = solver.add_manipulability_task(spec["frame"], "both", 1.0)
        manipulability.configure("manipulability", "soft", float(spec.get("manipulability_weight", 1e-3)))
    times = []
    for target in targets:
        start = time.perf_counter()
        robot.update_kinematics()
        frame_task.T_world_frame = target
        solver.solve(True)
        times.append((time.perf_counter() - start) * 1e6)
    robot.update_kinematics()
    error = float(np.linalg.norm(robot.get_T_world_frame(spec["frame"])[:3, 3] - targets[-1][:3, 3]))
    return times, error


def start_error(spec: dict, urdf: str) -> float | None:
    """How far [m] PlaCo's frame at q0 is from the caller's ``start`` pose, if given."""
    if "start" not in spec:
        return None
    robot = placo.RobotWrapper(spec["urdf"], placo.Flags.ignore_collisions, urdf)
    for name, value in zip(spec["joints"], spec["q0"]):
        robot.set_joint(name, value)
    robot.update_kinematics()
    return float(np.abs(robot.get_T_world_frame(spec["frame"]) - np.array(spec["start"], float)).max())


def main() -> int:
    spec = json.load(sys.stdin)
    urdf = arm_urdf(spec["urdf"], spec["joints"])
    whole = arm_urdf(spec["urdf"], None)
    periods: dict[str, list[float]] = {variant: [] for variant in VARIANTS}
    errors: dict[str, float] = {}
    for _ in range(int(spec.get("repeat", 1))):
        for variant in VARIANTS:
            times, errors[variant] = run_variant(spec, whole if variant.endswith(WHOLE) else urdf, variant)
            periods[variant] += times
    report = {
        "placo": version("placo"),
        "pinocchio": version("pin"),
        "start_error": start_error(spec, urdf),
        "variants": {
            variant: {
                "median_us": statistics.median(periods[variant]),
                "periods_us": periods[variant],
                "final_error_m": errors[variant],
            }
            for variant in VARIANTS
        },
    }
    json.dump(report, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
