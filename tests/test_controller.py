"""One period of the controller: fixed points, fallbacks and faults (docs/method.md §12)."""

import numpy as np
import pinocchio as pin
import pytest

from solver.controller import Controller
from solver.geometry import Obstacle
from solver.kinematics import KinematicState
from solver.qp import QpSolver
from solver.robots import load_robot
from solver.terms import Period
from solver.terms.collision import robot_pairs
from tests.conftest import Q_HOME


@pytest.fixture
def arm():
    return load_robot("baxter_right")


def period_for(robot, q, offset=(0.0, 0.0, 0.0), **kwargs):
    pose = robot.ee_pose(np.array(q))
    target = pin.SE3(pose.rotation, pose.translation + np.array(offset))
    return Period(t=1.0, dt=0.01, duration=2.0, target=target, **kwargs)


def assert_safe(robot, controller, q, command, previous=None):
    """The command against the robot's own limits, not against the box the controller clips to."""
    previous = np.zeros(7) if previous is None else previous
    qd, dt = command.qd, controller.dt
    assert np.all(np.isfinite(qd))
    assert np.all(np.abs(qd) <= robot.v_max), "velocity limit exceeded"
    q_next = np.asarray(q) + dt * qd
    assert np.all(q_next >= robot.q_min) and np.all(q_next <= robot.q_max), "steps past a position limit"
    # From rest (as in every test here) no position or velocity limit needs more than a_max to brake.
    assert np.all(np.abs(qd - previous) <= robot.a_max * dt + 1e-12), "acceleration limit exceeded"


def test_no_task_gives_zero_velocity(arm):
    controller = Controller(arm)
    command = controller.step(np.array(Q_HOME), period_for(arm, Q_HOME))
    assert command.status == "ok"
    np.testing.assert_allclose(command.qd, 0.0, atol=1e-9)


def test_tracking_moves_the_hand_toward_the_target(arm):
    controller = Controller(arm)
    q = np.array(Q_HOME)
    command = controller.step(q, period_for(arm, q, offset=(0.0, 0.0, 0.0001)))  # 1 cm/s from rest
    assert command.status == "ok"
    moved = arm.ee_pose(q + 0.01 * command.qd).translation - arm.ee_pose(q).translation
    np.testing.assert_allclose(moved, [0, 0, 0.0001], atol=1e-6)


def test_commands_never_jump_beyond_the_acceleration_limit(arm):
    controller = Controller(arm)
    q = np.array(Q_HOME)
    previous = np.zeros(7)
    for _ in range(20):  # a step of 5 cm asked at once: the arm speeds up gradually instead
        command = controller.step(q, period_for(arm, q, offset=(0.0, 0.0, 0.05)))
        assert np.all(np.abs(command.qd - previous) <= arm.a_max * 0.01 + 1e-12)
        previous, q = command.qd, q + 0.01 * command.qd
    assert np.abs(previous).max() > 0.5 * arm.a_max.min() * 0.01 * 10


def test_unreachable_step_falls_back_to_relaxation(arm):
    controller = Controller(arm)
    q = np.array(Q_HOME)
    command = controller.step(q, period_for(arm, q, offset=(0.0, 0.0, 0.5)))  # 50 m/s asked
    assert command.status == "relaxed"
    assert_safe(arm, controller, q, command)


@pytest.mark.parametrize("failure", ["none", "nan", "huge"])
def test_solver_failures_end_in_a_safe_stop(arm, monkeypatch, failure):
    outputs = {"none": None, "nan": np.full(7, np.nan), "huge": np.full(7, 1e6)}

    def broken(self, problem):
        out = outputs[failure]
        return None if out is None else np.resize(out, len(problem.g))

    monkeypatch.setattr(QpSolver, "solve", broken)
    controller = Controller(arm, backend="python")  # the compiled path's faults: tests/test_compiled.py
    q = np.array(Q_HOME)
    command = controller.step(q, period_for(arm, q, offset=(0.0, 0.0, 0.001)))
    assert command.status == "stopped"
    np.testing.assert_array_equal(command.qd, 0.0)


def test_solver_failing_once_falls_back_one_rung(arm, monkeypatch):
    calls = []
    real = QpSolver.solve

    def flaky(self, problem):
        calls.append(1)
        return None if len(calls) == 1 else real(self, problem)

    monkeypatch.setattr(QpSolver, "solve", flaky)
    controller = Controller(arm, values={"manipulability": {"alpha": 5000.0}}, backend="python")
    q = np.array(Q_HOME)
    command = controller.step(q, period_for(arm, q, offset=(0.0, 0.0, 0.001)))
    assert command.status == "relaxed"
    assert_safe(arm, controller, q, command)


def test_nan_in_the_state_gives_a_finite_command(arm):
    controller = Controller(arm)
    q = np.array(Q_HOME)
    q[2] = np.nan
    command = controller.step(q, period_for(arm, np.array(Q_HOME)))
    assert command.status == "stopped"
    assert np.all(np.isfinite(command.qd))


def test_command_at_a_joint_limit_never_steps_past_it(arm):
    controller = Controller(arm)
    q = np.array(Q_HOME)
    q[3] = arm.q_min[3]  # elbow on its lower limit
    previous = np.zeros(7)
    for offset in [(0.0, 0.0, 0.005), (0.0, 0.0, -0.005), (0.005, 0.005, 0.0)]:
        command = controller.step(q, period_for(arm, q, offset=offset))
        assert_safe(arm, controller, q, command, previous)
        previous = command.qd
        assert q[3] + 0.01 * command.qd[3] >= arm.q_min[3]


def test_obstacle_inside_security_distance_is_backed_away_from(arm):
    controller = Controller(arm)
    q = np.array(Q_HOME)
    state = KinematicState(arm, q)
    elbow = (state.capsule_a[3] + state.capsule_b[3]) / 2
    ball = Obstacle.from_dict(
        {"id": "b", "shape": "sphere", "center": (elbow + [0.0, 0.0, 0.2]).tolist(), "radius": 0.05}
    )
    d_s = controller.terms["collision"].values["d_s"]
    distance = robot_pairs(state, [ball], np.inf).distance.min()
    assert d_s - 0.005 < distance < d_s  # a few millimetres inside the security distance
    previous = np.zeros(7)
    for _ in range(20):
        state = KinematicState(arm, q)
        command = controller.step(q, period_for(arm, q, obstacles=[ball]))
        assert command.status == "ok"  # the damper's push is feasible: no fallback, no stop
        assert_safe(arm, controller, q, command, previous)
        pairs = command.info["pairs"]
        assert len(pairs) and pairs.distance.min() < d_s
        Jp = state.point_jacobians(arm.capsule_joints[pairs.body], pairs.p_robot)
        rate = np.einsum("pi,pin,n->p", pairs.normal, Jp, command.qd)  # toward the ball [m/s]
        assert np.all(rate[pairs.distance < d_s] < 0)  # every body inside d_s moves away from the ball
        previous, q = command.qd, q + 0.01 * command.qd
        after = robot_pairs(KinematicState(arm, q), [ball], np.inf).distance.min()
        assert after > distance, "the distance did not grow"
        distance = after
    assert distance > d_s - 0.001  # measured: 2.3 mm inside d_s at the start, 0.3 mm after 20 periods


def test_configure_is_all_or_nothing(arm):
    controller = Controller(arm)
    before = controller.parameters()
    with pytest.raises(ValueError, match="collision.d_s"):
        controller.configure({"manipulability": {"alpha": 10.0}, "collision": {"d_s": 0.5}})
    assert controller.parameters() == before
    with pytest.raises(ValueError, match="unknown"):
        controller.configure({"nonsense": {}})
