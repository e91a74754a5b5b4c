"""The built-in robots, their defaults, and the cached m_max of each (docs/method.md §6).

URDFs and meshes come from the example-robot-data wheel (no network). Recompute the cached
m_max with ``python -m solver mmax`` (writes the package's ``assets/m_max.json``).
"""

from __future__ import annotations

import json
import site
import sys
from dataclasses import dataclass
from functools import cache
from importlib.resources import as_file
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from solver.errors import ModelError
from solver.files import asset
from solver.kinematics import _jacobian_at, manipulability, manipulability_gradient
from solver.robot import RobotModel

M_MAX_FILE = asset("m_max.json")


@dataclass(frozen=True)
class RobotSpec:
    """How to build a built-in robot.

    Attributes:
        urdf: path below the example-robot-data share folder.
        joints: controlled joints, in the URDF's kinematic order.
        ee_frames: end-effector frames; the first carries the manipulability and gaze terms.
        collision_urdf: a URDF with simpler collision shapes, if the main one has meshes.
        q_home: an asymmetric start pose inside the limits [rad] (docs/method.md §14).
        a_max: acceleration limits [rad/s²] (docs/method.md §3); None: 4·v_max.
    """

    urdf: str
    joints: tuple[str, ...]
    ee_frames: tuple[str, ...]
    q_home: tuple[float, ...]
    collision_urdf: str | None = None
    a_max: tuple[float, ...] | None = None


_BAXTER = "robots/baxter_description/urdf/baxter.urdf"
_ARM = ("s0", "s1", "e0", "e1", "w0", "w1", "w2")
_RIGHT_HOME = (0.3, -0.4, -0.8, 1.2, 0.5, 1.0, 0.0)
_LEFT_HOME = (-0.3, -0.4, 0.8, 1.2, -0.5, 1.0, 0.0)
# Baxter publishes no acceleration limits. These reach v_max in 75-80 ms, well above the
# joint-limit damper's default deceleration (ξ_q·v_max/(ρ_i − ρ_s) ≈ 8.3 and 22 rad/s²) and
# enough for relaxation's return to the path (s2-singularity still ends on its goal).
_BAXTER_A_MAX = (20.0, 20.0, 20.0, 20.0, 50.0, 50.0, 50.0)
BUILT_IN: dict[str, RobotSpec] = {
    "baxter_right": RobotSpec(
        _BAXTER, tuple(f"right_{j}" for j in _ARM), ("right_gripper",), _RIGHT_HOME, a_max=_BAXTER_A_MAX
    ),
    "baxter_left": RobotSpec(
        _BAXTER, tuple(f"left_{j}" for j in _ARM), ("left_gripper",), _LEFT_HOME, a_max=_BAXTER_A_MAX
    ),
    # Both arms, both hands tracked; manipulability and gaze act on the right hand.
    "baxter_both": RobotSpec(
        _BAXTER,
        tuple(f"{side}_{j}" for side in ("left", "right") for j in _ARM),
        ("right_gripper", "left_gripper"),
        _LEFT_HOME + _RIGHT_HOME,
        a_max=_BAXTER_A_MAX * 2,
    ),
    "panda": RobotSpec(
        "robots/panda_description/urdf/panda.urdf",
        tuple(f"panda_joint{i}" for i in range(1, 8)),
        ("panda_hand",),
        (0.2, -0.3, 0.1, -2.0, 0.1, 1.8, 0.6),
        collision_urdf="robots/panda_description/urdf/panda_collision.urdf",
        a_max=(15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0),  # Franka's datasheet
    ),
}


def share_folder() -> Path:
    """The wheel's ``cmeel.prefix/share`` folder, where example-robot-data lives.

    Raises:
        ModelError: if the wheel is not installed.
    """
    for folder in [*site.getsitepackages(), *sys.path]:
        share = Path(folder) / "cmeel.prefix" / "share"
        if (share / "example-robot-data").is_dir():
            return share
    raise ModelError("example-robot-data is not installed (pip install example-robot-data)")


def cached_m_max() -> dict[str, float]:
    """The m_max values cached in ``assets/m_max.json``."""
    return json.loads(M_MAX_FILE.read_text()) if M_MAX_FILE.is_file() else {}


@cache
def load_robot(name: str) -> RobotModel:
    """Builds (once) the built-in robot ``name``.

    Raises:
        ModelError: for an unknown name, listing the built-in ones.
    """
    if name not in BUILT_IN:
        raise ModelError(f"unknown robot {name!r}; built-in robots: {', '.join(BUILT_IN)}")
    spec, share = BUILT_IN[name], share_folder()
    data = share / "example-robot-data"
    robot = RobotModel(
        name,
        data / spec.urdf,
        [share],
        list(spec.joints),
        list(spec.ee_frames),
        collision_urdf_path=data / spec.collision_urdf if spec.collision_urdf else None,
        urdf_label=f"example-robot-data/{spec.urdf}",
        m_max=cached_m_max().get(name),
        a_max=spec.a_max,
    )
    if robot.m_max is None:
        robot.m_max = compute_m_max(robot)
    return robot


def compute_m_max(robot: RobotModel, samples: int = 4000, ascents: int = 20, seed: int = 0) -> float:
    """Largest m over the joint box: random sampling, then local ascent from the best samples.

    Args:
        robot: the model.
        samples: random configurations drawn uniformly in the joint box.
        ascents: how many of the best samples start a bounded L-BFGS ascent.
        seed: of the random generator, so the value is reproducible.
    """
    rng = np.random.default_rng(seed)
    qs = rng.uniform(robot.q_min, robot.q_max, size=(samples, robot.nv))
    values = np.array([manipulability(_jacobian_at(robot, q)) for q in qs])
    best = 0.0
    bounds = list(zip(robot.q_min, robot.q_max))
    for q in qs[np.argsort(values)[-ascents:]]:

        def negative(x):
            J = _jacobian_at(robot, x)
            return -manipulability(J), -manipulability_gradient(J)

        result = minimize(negative, q, jac=True, bounds=bounds, method="L-BFGS-B")
        best = max(best, -float(result.fun))
    return best


def write_m_max(names: list[str]) -> dict[str, float]:
    """Computes m_max for ``names`` and merges them into the package's ``assets/m_max.json`` (a checkout's own)."""
    values = cached_m_max()
    for name in names:
        values[name] = round(compute_m_max(load_robot(name)), 6)
    with as_file(M_MAX_FILE) as path:
        path.write_text(json.dumps(values, indent=2, sort_keys=True) + "\n")
    return values
