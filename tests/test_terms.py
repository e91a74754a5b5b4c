"""The terms' own rules: the velocity damper, the stiffness profile, the convex Hessian."""

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given
from hypothesis import strategies as st

from solver import scenario
from solver.controller import Controller
from solver.errors import ScenarioError
from solver.kinematics import KinematicState, manipulability_hessian
from solver.qp import Layout
from solver.robots import load_robot
from solver.terms import CollisionAvoidance, HumanAwareness, JointLimits, Manipulability, Period, Relaxation
from solver.terms.joint_limits import velocity_box
from solver.terms.manipulability import convex_second_order
from solver.terms.relaxation import quintic, stiffness
from tests.conftest import run

ARM = load_robot("baxter_right")


@given(st.integers(0, 2**31), st.floats(0.05, 0.5), st.floats(0.0, 0.04), st.floats(0.1, 10.0))
def test_velocity_box_admits_rest_and_never_steps_past_a_limit(seed, rho_i, rho_s, xi):
    q = np.random.default_rng(seed).uniform(ARM.q_min, ARM.q_max)
    lower, upper = velocity_box(q, ARM.q_min, ARM.q_max, ARM.v_max, rho_i, rho_s, xi, 0.01)
    assert np.all(lower <= 0) and np.all(upper >= 0)
    assert np.all(q + 0.01 * upper <= ARM.q_max + 1e-12) and np.all(q + 0.01 * lower >= ARM.q_min - 1e-12)
    assert np.all(-ARM.v_max <= lower) and np.all(upper <= ARM.v_max)


def test_velocity_box_stops_at_the_safety_margin():
    q = ARM.q_max - 0.02  # exactly at ρ_s
    _, upper = velocity_box(q, ARM.q_min, ARM.q_max, ARM.v_max, 0.2, 0.02, 1.0, 0.01)
    np.testing.assert_allclose(upper, 0.0, atol=1e-12)
    _, upper = velocity_box(ARM.q_max - 0.11, ARM.q_min, ARM.q_max, ARM.v_max, 0.2, 0.02, 1.0, 0.01)
    np.testing.assert_allclose(upper, 0.5)  # halfway through the influence band: ξ/2


def test_stiffness_profile_is_stiff_at_the_ends_and_smooth():
    f = lambda t: stiffness(t, 6.0, 1.0, 0.01, 1e8)  # noqa: E731
    assert f(0.0) == 1e8 and f(6.0) == 1e8 and f(3.0) == 0.01
    assert f(1.0) == pytest.approx(0.01) and f(5.0) == pytest.approx(0.01)
    h = 1e-4
    for x in (0.0, 1.0):  # σ' and σ'' vanish at both ends
        assert abs(quintic(x + h) - quintic(x - h)) / (2 * h) < 1e-6
        assert abs(quintic(x + h) - 2 * quintic(x) + quintic(x - h)) / h**2 < 1e-2
    assert stiffness(0.4, 1.0, 1.0, 0.01, 1e8) > 0.01  # T_ρ capped at T_f / 2: still ramping
    assert stiffness(0.5, 1.0, 1.0, 0.01, 1e8) == pytest.approx(0.01)


def test_the_log_profile_moves_the_weight_in_log_space_and_the_papers_profile_in_value():
    # σ(½) = ½: halfway through the ramp the weight is the geometric mean of Q_high and Q_low
    # in log space (1e3 here), the arithmetic mean in the papers' value space.
    assert stiffness(0.5, 6.0, 1.0, 0.01, 1e8, "log") == pytest.approx(1e3)
    assert stiffness(5.5, 6.0, 1.0, 0.01, 1e8, "log") == pytest.approx(1e3)
    assert stiffness(0.5, 6.0, 1.0, 0.01, 1e8, "value") == pytest.approx((1e8 + 0.01) / 2)


@given(st.integers(0, 2**31), st.floats(1.0, 1e7))
def test_second_order_term_keeps_the_qp_convex(seed, alpha):
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(7, 7))
    H_m = (M + M.T) / 2
    added, clipped = convex_second_order(H_m, alpha, 0.01, 1.0)
    eigenvalues = np.linalg.eigvalsh(np.eye(7) + added)
    assert eigenvalues.min() >= -1e-9
    assert clipped == int(np.sum(np.linalg.eigvalsh(np.eye(7) - alpha * 1e-4 * H_m) < 0))


def test_second_order_term_changes_the_qp_where_the_hessian_has_a_positive_part():
    rng = np.random.default_rng(0)
    while True:  # a configuration where m is locally convex in some direction (H_m has a positive eigenvalue)
        q = ARM.random_configuration(rng, margin=0.05)
        H_m = manipulability_hessian(ARM, q, "analytic")
        if np.linalg.eigvalsh(H_m).max() > 0.1:
            break
    state, dt, top = KinematicState(ARM, q), 0.01, np.linalg.eigvalsh(H_m).max()
    pose = ARM.ee_pose(q)
    period = Period(t=0.5, dt=dt, duration=1.0, target=pin.SE3(pose.rotation, pose.translation + [0, 0, 1e-4]))

    def block(alpha, order):
        return Manipulability({"alpha": alpha, "order": order}).block(state, period, Layout(ARM.nv))

    small, large = 0.5 / (dt**2 * top), 4.0 / (dt**2 * top)  # below and beyond q_weight − α T² λ_max = 0
    assert "qd" not in block(small, 1).H and "hessian_clipped" not in block(small, 1).info
    exact = block(small, 2)
    np.testing.assert_allclose(exact.g["qd"], block(small, 1).g["qd"])  # the gradient term is the same
    np.testing.assert_allclose(exact.H["qd"], -small * dt**2 * H_m, atol=1e-12)  # the whole −α T² H_m, unclipped
    assert exact.info["hessian_clipped"] == 0
    clipped = block(large, 2)
    assert clipped.info["hessian_clipped"] == np.sum(np.linalg.eigvalsh(np.eye(7) - large * dt**2 * H_m) < 0) > 0
    assert np.linalg.eigvalsh(np.eye(7) + clipped.H["qd"]).min() >= -1e-9
    assert np.abs(clipped.H["qd"] + large * dt**2 * H_m).max() > 1e-3  # clipped: not −α T² H_m any more
    # and the command changes with it (from rest the acceleration box binds four joints; measured: the
    # others move by up to 1.9e-5 rad/s, ProxQP's tolerance being 1e-9)
    first, second = (Controller(ARM, dt, {"manipulability": {"alpha": small, "order": o}}) for o in (1, 2))
    assert np.abs(first.step(q, period).qd - second.step(q, period).qd).max() > 1e-6


def test_hessian_clipped_periods_are_counted_where_the_hessian_is_indefinite():
    base = scenario.read("s3-obstacle-elbow").data
    alpha, dt = 1e7, base["dt"]
    result = run(base, manipulability={"alpha": alpha, "order": 2})
    assert result["summary"]["fallbacks"] == 0  # every period ran the term, at the rung "ok"
    # the count, recomputed from the configurations the run went through
    expected = sum(
        np.linalg.eigvalsh(np.eye(7) - alpha * dt**2 * manipulability_hessian(ARM, np.array(q), "analytic")).min() < 0
        for q in result["q"][:-1]
    )
    assert result["summary"]["hessian_clipped_periods"] == expected > 0  # measured: 376 of 400
    assert run(base, manipulability={"alpha": alpha, "order": 1})["summary"]["hessian_clipped_periods"] == 0


@pytest.mark.parametrize(
    "term,updates,field",
    [
        (CollisionAvoidance, {"d_s": 0.2, "d_i": 0.1}, "collision.d_s"),
        (CollisionAvoidance, {"d_i": float("nan")}, "collision.d_i"),
        (JointLimits, {"rho_s": 0.3}, "joint_limits.rho_s"),
        (Manipulability, {"alpha": float("inf")}, "manipulability.alpha"),
        (Manipulability, {"approach": "cubic"}, "manipulability.approach"),
        (HumanAwareness, {"beta": -1.0}, "human.beta"),
        (HumanAwareness, {"eye": [0, 0, 0]}, "human.eye"),
        (Relaxation, {"enabled": 1}, "relaxation.enabled"),
        (Relaxation, {"bound": [1, 2]}, "relaxation.bound"),
    ],
)
def test_bad_parameters_are_rejected_naming_the_field(term, updates, field):
    instance = term()
    before = dict(instance.values)
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")) as error:
        instance.configure(updates)
    assert error.value.field == field
    assert instance.values == before
