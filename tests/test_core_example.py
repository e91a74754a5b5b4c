"""The C++ example (examples/period.cpp): a program that links the core's library and runs a
scenario's periods as a robot's real-time controller would, against the Python reference."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from solver import compiled, runner, scenario
from solver.controller import Controller
from solver.geometry import Obstacle
from solver.kinematics import KinematicState
from solver.trajectory import trajectory_from_spec

ROOT = Path(__file__).resolve().parents[1]
BUILD = ROOT / "build"  # the editable install's CMake tree (make setup)
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not compiled.available(), reason="the compiled core is not built"),
]


def numbers(values) -> str:
    return " ".join(repr(float(v)) for v in np.ravel(values))


def description(s: scenario.Scenario) -> str:
    """The scenario as the example reads it (examples/period.cpp's header)."""
    robot = s.robot
    ends = robot.capsule_ends_joint[:, :3]
    capsules = [
        f"{joint} {numbers(a)} {numbers(b)} {float(radius)!r}"
        for joint, a, b, radius in zip(robot.capsule_joints, ends[0::2], ends[1::2], robot.capsule_radii)
    ]
    start_q = KinematicState(robot, s.q0).end_effectors[0]
    trajectory = trajectory_from_spec(pin.SE3(start_q.R, start_q.p), s.data["trajectory"])
    segments = [
        f"{numbers(g.start.rotation)} {numbers(g.start.translation)} {numbers(g.goal.rotation)} "
        f"{numbers(g.goal.translation)} {float(g.duration)!r}"
        for g in trajectory.segments
    ]
    obstacles = compiled.packed([Obstacle.from_dict(o) for o in s.data["obstacles"]])
    lines = [
        f"urdf {robot.urdf_path}",
        f"joints {robot.nv} {' '.join(robot.joint_names)}",
        f"ee_frames {len(robot.ee_frames)} {' '.join(robot.ee_frames)}",
        f"capsules {len(capsules)}",
        *capsules,
        *(f"{name} {numbers(getattr(robot, name))}" for name in ("q_min", "q_max", "v_max", "a_max")),
        f"m_max {float(robot.m_max)!r}",
        f"segments {len(segments)}",
        *segments,
        f"obstacles {len(obstacles)}",
        *(numbers(row) for row in obstacles),
        f"dt {float(s.dt)!r}",
        f"steps {int(round(trajectory.duration / s.dt))}",
        f"q0 {numbers(s.q0)}",
    ]
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def example() -> Path:
    assert (BUILD / "CMakeCache.txt").exists(), "no CMake tree in build/: run make setup"
    cmake = shutil.which("cmake", path=f"{Path(sys.executable).parent}:{os.environ['PATH']}")  # make setup's
    subprocess.run([cmake, "--build", str(BUILD), "--target", "period_example"], check=True, capture_output=True)
    return BUILD / "period_example"


def test_the_example_runs_a_scenario_as_the_python_reference_does(example, tmp_path, monkeypatch):
    s = scenario.read("s3-obstacle-elbow")  # an obstacle at the elbow, every parameter at its default
    assert s.term_values() == {section: term.values for section, term in Controller(s.robot).terms.items()}
    path = tmp_path / "s3.txt"
    path.write_text(description(s))
    printed = subprocess.run([str(example), str(path)], check=True, capture_output=True, text=True).stdout.split("\n")
    monkeypatch.setenv("COBOT_BACKEND", "python")
    result = runner.run(s)
    *statuses, final, _ = printed
    assert statuses == result["status"][: len(statuses)] and len(statuses) == len(result["q"]) - 1
    np.testing.assert_allclose(np.array(final.split(), float), result["q"][-1], atol=1e-9)


def test_the_example_names_what_it_cannot_read(example, tmp_path):
    path = tmp_path / "broken.txt"
    path.write_text("urdf /nowhere.urdf\njoints 1 j\nee_frames 1 hand\ncapsules 0\n")
    done = subprocess.run([str(example), str(path)], capture_output=True, text=True)
    assert done.returncode == 1 and "period_example: expected 'q_min'" in done.stderr
