"""The controller keeps its promises when things go wrong: random states and scenes,
injected solver faults, NaN state, the singularity guard and the latched fault."""

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from solver.controller import LATCH_PERIODS, Controller
from solver.geometry import Obstacle
from solver.kinematics import KinematicState
from solver.qp import QpSolver
from solver.robots import load_robot
from solver.terms import Human, Period
from solver.terms.collision import robot_pairs
from tests.conftest import Q_HOME, run, shipped

ARM = load_robot("baxter_right")
DT = 0.01


def period(q, offset, obstacles=(), human=None, t=1.0):
    pose = ARM.ee_pose(np.asarray(q))
    target = pin.SE3(pose.rotation, pose.translation + np.asarray(offset))
    return Period(t=t, dt=DT, duration=2.0, target=target, obstacles=list(obstacles), human=human)


@st.composite
def situations(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    q = rng.uniform(ARM.q_min, ARM.q_max)
    state = KinematicState(ARM, q)
    # obstacles around the arm's bodies: some already inside d_i, some moving toward the arm
    bodies = (state.capsule_a + state.capsule_b) / 2
    obstacles = []
    for i in range(draw(st.integers(0, 3))):
        body = bodies[rng.integers(len(bodies))]
        center = body + rng.normal(size=3) / np.sqrt(3) * rng.uniform(0.1, 0.3)
        moving = draw(st.booleans())
        velocity = (body - center) / np.linalg.norm(body - center) * 0.05 if moving else np.zeros(3)
        obstacles.append(
            Obstacle.from_dict(
                {
                    "id": f"o{i}",
                    "shape": "sphere",
                    "center": center.tolist(),
                    "radius": 0.05,
                    "velocity": velocity.tolist(),
                }
            )
        )
    values = {
        "manipulability": {
            "alpha": draw(st.sampled_from([0.0, 100.0, 5000.0, 1e5])),
            "order": draw(st.sampled_from([1, 2])),
            "approach": draw(st.sampled_from(["linear", "quadratic"])),
        },
        "human": {
            "beta": draw(st.sampled_from([0.0, 10.0, 1000.0])),
            "approach": draw(st.sampled_from(["linear", "quadratic"])),
            "model": draw(st.sampled_from(["ray", "line"])),
        },
        "relaxation": {"enabled": draw(st.booleans()), "q_low": draw(st.sampled_from([0.01, 1.0, 100.0]))},
        "collision": {"xi": draw(st.sampled_from([0.1, 1.0, 5.0]))},
    }
    human = Human(state.p_ee + rng.uniform(-1, 1, 3), rng.normal(size=3))
    offset = rng.uniform(-0.003, 0.003, 3)  # up to 0.3 m/s asked of the hand
    return q, obstacles, human, values, offset


@pytest.mark.parametrize("backend", ["python", "compiled"])
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(situations())
def test_every_command_is_finite_and_within_every_limit(backend, situation):
    q, obstacles, human, values, offset = situation
    controller = Controller(ARM, DT, values, backend=backend)
    previous = np.zeros(ARM.nv)
    d_s = controller.terms["collision"].values["d_s"]
    for k in range(15):
        command = controller.step(q, period(q, offset, obstacles, human, t=k * DT))
        qd = command.qd
        assert np.isfinite(qd).all()
        assert np.all(np.abs(qd) <= ARM.v_max)
        q_next = q + DT * qd
        assert np.all(q_next >= ARM.q_min) and np.all(q_next <= ARM.q_max)
        # Against the robot's a_max, not the box the controller clips to. Only a position limit may
        # override it: a joint entering its damper's band ρ_i faster than the damper allows there
        # brakes harder (measured: 33 of 6000 periods, 1.5 → 0.96 rad/s). Nothing may speed up or reverse.
        jump = np.abs(qd - previous) > ARM.a_max * DT + 1e-12
        toward = np.where(previous > 0, ARM.q_max - q, q - ARM.q_min)  # margin to the limit it moves toward
        braking = (qd * previous >= 0) & (np.abs(qd) < np.abs(previous))
        rho_i = controller.terms["joint_limits"].values["rho_i"]
        assert np.all(~jump | (braking & (toward < rho_i))), "acceleration limit exceeded"
        static = [o for o in obstacles if not o.velocity.any()]
        if static and controller.terms["collision"].values["enabled"]:
            before = robot_pairs(command.state, static, np.inf).distance.min()
            after = robot_pairs(KinematicState(ARM, q_next), static, np.inf).distance.min()
            if before >= d_s:  # measured: never below d_s (closest d_s + 1.2 mm, 400 examples)
                assert after >= d_s - 5e-4, "the security distance was lost"
        previous, q = qd, q_next
        obstacles = [o.moved(DT) for o in obstacles]


def test_solver_failing_at_chosen_periods_is_survived(monkeypatch):
    real, calls = QpSolver.solve, {"n": 0}
    failing = set(range(40, 60)) | {100, 101}

    def sometimes(self, problem):
        calls["n"] += 1
        return None if period_index["k"] in failing else real(self, problem)

    period_index = {"k": 0}
    monkeypatch.setattr(QpSolver, "solve", sometimes)  # the compiled path's faults: tests/test_compiled.py
    controller = Controller(ARM, DT, {"manipulability": {"alpha": 5000.0}}, backend="python")
    q, previous = np.array(Q_HOME), np.zeros(7)
    for k in range(150):
        period_index["k"] = k
        command = controller.step(q, period(q, [0.0, 0.0, 0.0005]))
        assert np.isfinite(command.qd).all()
        assert np.all(np.abs(command.qd - previous) <= ARM.a_max * DT + 1e-12)
        assert (command.status == "stopped") == (k in failing)
        previous, q = command.qd, q + DT * command.qd
    assert np.abs(previous).max() > 0  # it resumed after the faults


def test_garbage_from_the_solver_is_never_applied(monkeypatch):
    monkeypatch.setattr(QpSolver, "solve", lambda self, problem: np.full(len(problem.g), 1e3))
    controller = Controller(ARM, DT, backend="python")
    q = np.array(Q_HOME)
    command = controller.step(q, period(q, [0.0, 0.0, 0.0005]))
    assert command.status == "stopped" and np.all(command.qd == 0)


def test_a_persistent_fault_latches_until_reset(monkeypatch):
    monkeypatch.setattr(QpSolver, "solve", lambda self, problem: None)
    controller = Controller(ARM, DT, backend="python")
    q = np.array(Q_HOME)
    statuses = [controller.step(q, period(q, [0, 0, 0.0005])).status for _ in range(LATCH_PERIODS + 5)]
    assert statuses[LATCH_PERIODS - 1] == "stopped" and statuses[-1] == "fault_latched"
    monkeypatch.undo()
    assert controller.step(q, period(q, [0, 0, 0.0005])).status == "fault_latched"  # the solver is back: still
    controller.reset()
    assert controller.step(q, period(q, [0, 0, 0.0005])).status == "ok"


def test_nan_state_decelerates_to_rest():
    controller = Controller(ARM, DT)
    q = np.array(Q_HOME)
    moving = None
    for _ in range(10):  # get moving first
        moving = controller.step(q, period(q, [0.0, 0.0, 0.002]))
        q = q + DT * moving.qd
    broken = q.copy()
    broken[1] = np.nan
    command = controller.step(broken, period(q, [0.0, 0.0, 0.002]))
    assert np.isfinite(command.qd).all()
    assert np.all(np.abs(command.qd - moving.qd) <= ARM.a_max * DT + 1e-12)
    # the joint without a reading brakes as fast as it may
    assert command.qd[1] == pytest.approx(moving.qd[1] - np.sign(moving.qd[1]) * min(abs(moving.qd[1]), 0.2))


def test_singularity_guard_slows_the_task_and_keeps_the_index_up():
    base = shipped("s2-singularity")
    stretch = {
        **base,
        "trajectory": {"duration": 3.0, "goal": {"offset": [0.2, -0.38, -0.11]}},
        "relaxation": {"enabled": False},
        "manipulability": {"alpha": 0.0},
    }
    guarded = run(stretch, singularity={"m_slow": 0.3, "m_stop": 0.1})
    unguarded = run(stretch, singularity={"enabled": False})
    assert min(unguarded["manipulability_normalized"]) < 0.01  # nearly lost rank
    # braking within the acceleration limit overshoots m_stop a little, never to the singularity
    assert min(guarded["manipulability_normalized"]) >= 0.05
    assert any(s.startswith("singularity_") for s in guarded["status"])
    assert guarded["summary"]["guard_periods"] > 0


def test_guard_parameters_are_checked():
    with pytest.raises(ValueError, match="singularity.m_stop"):
        Controller(ARM, DT, {"singularity": {"m_slow": 0.1, "m_stop": 0.2}})


# Found by test_invariants' random scenarios: strict tracking down past a ball at the elbow, a
# person watching from over a metre away. Where the strict QP fails, the person, far beyond d_i,
# shapes none of its rows: it is a fallback (relaxation forced), not a protective stop that
# held the hand 1.2 mm off its path for 0.7 s because a second solve happened to converge.
FAR_PERSON_STRICT = {
    "name": "far-person-strict",
    "q0": [
        0.4593769480923225,
        -0.19316180775476693,
        -0.9163883181163897,
        1.4613305495550977,
        0.23370190886708742,
        1.0929294130725133,
        -0.023399259633054226,
    ],
    "trajectory": {"duration": 1.5, "goal": {"offset": [0.0, 0.0, -0.125]}},
    "manipulability": {"alpha": 0.0},
    "relaxation": {"enabled": False},
    "human": {
        "eye": [-0.5789250940115763, -1.3397618133737388, -0.9049487799474883],
        "gaze": [0.6607687702830534, 0.042747400492988474, -2.388111555544528],
        "beta": 0.0,
    },
    "obstacles": [
        {
            "id": "o0",
            "shape": "sphere",
            "center": [0.08266824698564793, -0.8634156335365258, -0.14799020351165426],
            "radius": 0.05,
        }
    ],
}


@pytest.mark.parametrize("backend", ["compiled", "python"])
def test_a_failure_the_person_plays_no_part_in_is_a_fallback_not_a_protective_stop(backend, monkeypatch):
    if backend == "python":
        monkeypatch.setenv("COBOT_BACKEND", "python")
    result = run(FAR_PERSON_STRICT)
    assert "relaxed" in result["status"]  # the strict QP does fail: the ladder relaxes it
    assert "protective_stop" not in result["status"] and result["summary"]["protective_stops"] == 0
    assert result["summary"]["min_human_separation"] > 1.0


@pytest.mark.parametrize("backend", ["compiled", "python"])
def test_a_solver_fault_with_a_person_far_away_is_a_fallback_not_a_protective_stop(backend, monkeypatch):
    """The period's first solve fails (an injected solver fault) while the person, 2 m away,
    shapes none of the QP's rows: the ladder goes on to its next rung; the second solve, which
    converges, must not make the person the cause and stop the arm."""
    controller = Controller(ARM, DT, backend=backend)
    if backend == "compiled":
        controller.compiled.inject_fault("fail", calls=1)
    else:
        real, calls = QpSolver.solve, {"n": 0}

        def first_fails(self, problem):
            calls["n"] += 1
            return None if calls["n"] == 1 else real(self, problem)

        monkeypatch.setattr(QpSolver, "solve", first_fails)
    q = np.array(Q_HOME)
    far = Human(ARM.ee_pose(q).translation + [2.0, 0.0, 0.0], np.array([-1.0, 0.0, 0.0]))
    command = controller.step(q, period(q, [0.0, 0.0, 0.0005], human=far))
    assert command.status == "relaxed" and not controller.protective
