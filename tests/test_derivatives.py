"""Every analytic derivative against central differences (docs/method.md §4, §6, §7)."""

import numpy as np
import pinocchio as pin
import pytest

from solver.geometry import Obstacle, closest_gaze_point
from solver.kinematics import (
    KinematicState,
    manipulability,
    manipulability_gradient,
    manipulability_hessian,
    numeric_manipulability_gradient,
)
from solver.terms.collision import robot_pairs

CONFIGURATIONS = 20


def configurations(robot, seed=0):
    """Random configurations away from singularities, where differences are well conditioned."""
    rng = np.random.default_rng(seed)
    found = []
    while len(found) < CONFIGURATIONS:
        q = robot.random_configuration(rng, margin=0.05)
        if KinematicState(robot, q).m > 0.02 * robot.m_max:
            found.append(q)
    return found


def central_difference(f, q, h=1e-6):
    return np.array([(f(q + e) - f(q - e)) / (2 * h) for e in np.eye(len(q)) * h])


def jacobian_derivatives(J: np.ndarray) -> np.ndarray:
    """∂J/∂q_i for a chain of revolute joints, from J alone (Haviland & Corke 2023), as a tensor.

    With J = [J_v; J_ω] at the EE in world axes, a = min(i, j), b = max(i, j):
    ∂J_v,j/∂q_i = J_ω,a × J_v,b and ∂J_ω,j/∂q_i = J_ω,i × J_ω,j for i < j (else 0).

    Returns:
        (n, 6, n) array: entry [i] is ∂J/∂q_i.
    """
    n = J.shape[1]
    Jv, Jw = J[:3].T, J[3:].T  # (n, 3) columns
    idx = np.arange(n)
    low, high = np.minimum.outer(idx, idx), np.maximum.outer(idx, idx)
    dv = np.cross(Jw[low], Jv[high])  # (i, j, 3)
    dw = np.cross(Jw[:, None, :], Jw[None, :, :]) * (idx[:, None] < idx[None, :])[..., None]
    return np.concatenate([dv, dw], axis=2).transpose(0, 2, 1)


def test_jacobian_derivatives_match_differences(robot):
    for q in configurations(robot)[:5]:
        analytic = jacobian_derivatives(KinematicState(robot, q).J)
        numeric = central_difference(lambda x: KinematicState(robot, x).J, q)
        np.testing.assert_allclose(analytic, numeric, atol=1e-6)


def test_manipulability_gradient_is_the_trace_formula(robot):
    """The solver's O(n²) regrouping equals m · trace(J⁺ ∂J/∂q_i) on the ∂J/∂q tensor (docs/method.md §6)."""
    for q in configurations(robot)[:5]:
        state = KinematicState(robot, q)
        reference = state.m * np.einsum("cr,irc->i", np.linalg.pinv(state.J), jacobian_derivatives(state.J))
        np.testing.assert_allclose(state.manipulability_gradient, reference, rtol=1e-10, atol=1e-12)


def test_manipulability_gradient_matches_differences(robot):
    for q in configurations(robot):
        analytic = KinematicState(robot, q).manipulability_gradient
        # h = 1e-5: round-off in m (≈1e-12 relative) dominates below it.
        numeric = central_difference(lambda x: manipulability(KinematicState(robot, x).J), q, h=1e-5)
        np.testing.assert_allclose(analytic, numeric, atol=1e-7)
        np.testing.assert_allclose(numeric_manipulability_gradient(robot, q), analytic, atol=1e-6)


def test_manipulability_gradient_holds_on_prismatic_joints():
    """The closed form from J alone needs 1-DoF joints in a chain, not revolute ones: a prismatic
    column has ω_j = 0 and the same ∂J/∂q_i (docs/method.md §6)."""
    rng = np.random.default_rng(0)
    model = pin.Model()
    parent = 0
    kinds = (pin.JointModelRZ, pin.JointModelPX, pin.JointModelRY, pin.JointModelRZ, pin.JointModelPZ, pin.JointModelRX)
    for k, joint in enumerate(kinds + (pin.JointModelRY,)):  # 7 joints, so that J Jᵀ has full rank
        placement = pin.SE3(pin.exp3(rng.normal(size=3) * 0.5), rng.normal(size=3) * 0.3)
        parent = model.addJoint(parent, joint(), placement, f"joint{k}")
    hand = pin.Frame("hand", parent, 0, pin.SE3(np.eye(3), np.array([0.1, 0.05, 0.2])), pin.FrameType.OP_FRAME)
    frame, data = model.addFrame(hand), model.createData()

    def jacobian(q):
        return pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)

    for _ in range(5):
        q = rng.uniform(-1, 1, model.nv)
        numeric = central_difference(lambda x: manipulability(jacobian(x)), q, h=1e-5)
        np.testing.assert_allclose(manipulability_gradient(jacobian(q)), numeric, atol=1e-7)


def second_differences(f, q, h):
    """∂²f/∂q_i∂q_j from values of f alone: the three- and four-point central stencils, O(h²)."""
    n, f0 = len(q), f(q)
    E = np.eye(n) * h
    H = np.empty((n, n))
    for i in range(n):
        H[i, i] = (f(q + E[i]) - 2 * f0 + f(q - E[i])) / h**2
        for j in range(i + 1, n):
            corners = f(q + E[i] + E[j]) - f(q + E[i] - E[j]) - f(q - E[i] + E[j]) + f(q - E[i] - E[j])
            H[i, j] = H[j, i] = corners / (4 * h**2)
    return H


def test_manipulability_hessian_matches_second_differences_of_the_index(robot):
    """Against the index itself, not the solver's gradient: m = √det(J Jᵀ) with numpy's det, second
    differences at h = 1e-3 and 5e-4 combined by Richardson (O(h⁴)); the solver differentiates its
    exact gradient at 1e-5. Measured: within 4.3e-7 on Panda, 3e-8 on Baxter (entries up to 0.48)."""

    def index(x):
        J = KinematicState(robot, x).J
        return float(np.sqrt(np.linalg.det(J @ J.T)))

    for q in configurations(robot):
        analytic = manipulability_hessian(robot, q, "analytic")
        reference = (4 * second_differences(index, q, 5e-4) - second_differences(index, q, 1e-3)) / 3
        np.testing.assert_allclose(analytic, reference, rtol=0, atol=1e-6)
        np.testing.assert_allclose(manipulability_hessian(robot, q, "numeric", h=1e-4), analytic, rtol=2e-4, atol=1e-5)


@pytest.mark.parametrize("model", ["ray", "line"])
def test_gaze_distance_gradient_matches_differences(robot, model):
    rng = np.random.default_rng(1)
    checked = 0
    for q in configurations(robot):
        eye, gaze = rng.uniform(-1, 1, 3), rng.normal(size=3)
        state = KinematicState(robot, q)
        point = closest_gaze_point(state.p_ee, eye, gaze, model)
        along = (state.p_ee - eye) @ gaze / np.linalg.norm(gaze)
        if point.distance < 1e-3 or abs(along) < 1e-3:
            continue  # not differentiable there (on the line, or at the ray's start)
        analytic = point.row @ state.J[:3]

        def distance(x, eye=eye, gaze=gaze):
            return closest_gaze_point(KinematicState(robot, x).p_ee, eye, gaze, model).distance

        numeric = central_difference(distance, q)
        np.testing.assert_allclose(analytic, numeric, atol=1e-7)
        checked += 1
    assert checked >= 15


SHAPES = [
    {"id": "s", "shape": "sphere", "center": [0.5, -0.4, 0.3], "radius": 0.08},
    {"id": "c", "shape": "capsule", "a": [0.4, -0.6, 0.0], "b": [0.7, -0.2, 0.5], "radius": 0.05},
    {
        "id": "b",
        "shape": "box",
        "center": [0.6, -0.3, 0.2],
        "size": [0.2, 0.3, 0.1],
        "orientation": [0.9238795, 0.0, 0.3826834, 0.0],
    },
]


@pytest.mark.parametrize("spec", SHAPES, ids=lambda s: s["shape"])
def test_obstacle_distance_gradient_matches_differences(robot, spec):
    """∂d/∂q = −nᵀ J_p(q, p1) for every (body, obstacle) pair (docs/method.md §4)."""
    obstacle = Obstacle.from_dict(spec)
    checked = 0
    for q in configurations(robot, seed=2):
        pairs = robot_pairs(KinematicState(robot, q), [obstacle], np.inf)
        state = KinematicState(robot, q)
        for i in range(len(pairs)):
            if pairs.distance[i] < 0.01:
                continue  # overlapping or touching: no unique closest points
            body = pairs.body[i]
            Jp = state.point_jacobians(robot.capsule_joints[[body]], pairs.p_robot[[i]])[0]
            analytic = -pairs.normal[i] @ Jp

            def distance(x, body=body):
                p = robot_pairs(KinematicState(robot, x), [obstacle], np.inf)
                return p.distance[p.body == body][0]

            numeric = central_difference(distance, q, h=1e-6)
            np.testing.assert_allclose(analytic, numeric, atol=2e-5)
            checked += 1
            break  # one pair per configuration keeps the test short
    assert checked >= 15
