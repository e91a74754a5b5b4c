"""One period's kinematics: EE pose and Jacobian, manipulability and its derivatives.

Everything a term needs about the robot at ``q`` is computed here once per period.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import pinocchio as pin

from solver.robot import RobotModel

_LWA = pin.LOCAL_WORLD_ALIGNED


def manipulability(J: np.ndarray) -> float:
    """Yoshikawa's index m = sqrt(det(J Jᵀ)) (FORMULATION §6)."""
    return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))


def jacobian_derivatives(J: np.ndarray) -> np.ndarray:
    """∂J/∂q_i for a chain of revolute joints, from J alone (Haviland & Corke 2023).

    With J = [J_v; J_ω] at the EE in world axes, a = min(i, j), b = max(i, j):
    ∂J_v,j/∂q_i = J_ω,a × J_v,b and ∂J_ω,j/∂q_i = J_ω,i × J_ω,j for i < j (else 0).
    Columns of joints that do not move the EE are zero in J and stay zero here.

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


def manipulability_gradient(J: np.ndarray) -> np.ndarray:
    """Exact ∇m: ∂m/∂q_i = m · trace(J⁺ ∂J/∂q_i) (FORMULATION §6, Park)."""
    m = manipulability(J)
    if m < 1e-12:
        return np.zeros(J.shape[1])
    J_pinv = np.linalg.solve(J @ J.T, J).T  # (n, 6)
    return m * np.einsum("cr,irc->i", J_pinv, jacobian_derivatives(J))


class KinematicState:
    """The robot's kinematics at one configuration.

    Args:
        robot: the model; its Pinocchio data is overwritten.
        q: configuration [rad].

    Attributes:
        q, p_ee [m], R_ee, J (6×n, LOCAL_WORLD_ALIGNED at the EE), m.
        capsule_a, capsule_b: (B, 3) robot collision capsule ends in the world [m].
    """

    def __init__(self, robot: RobotModel, q: np.ndarray):
        self.robot = robot
        self.q = np.array(q, float)
        model, data = robot.model, robot.data
        pin.computeJointJacobians(model, data, self.q)
        pin.updateFramePlacements(model, data)
        pose = data.oMf[robot.ee_frame_id]
        self.p_ee, self.R_ee = pose.translation.copy(), pose.rotation.copy()
        self.J = pin.getFrameJacobian(model, data, robot.ee_frame_id, _LWA)
        self.m = manipulability(self.J)
        self._J_world = data.J.copy()  # spatial axes at the world origin, for point Jacobians
        caps = robot.capsules
        rotations = np.array([data.oMi[c.joint].rotation for c in caps])
        origins = np.array([data.oMi[c.joint].translation for c in caps])
        self.capsule_a = origins + np.einsum("kij,kj->ki", rotations, np.array([c.a_joint for c in caps]))
        self.capsule_b = origins + np.einsum("kij,kj->ki", rotations, np.array([c.b_joint for c in caps]))

    def point_jacobians(self, joints: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Translational Jacobians J_p(q, p) of world points moving with given joints.

        Args:
            joints: (K,) index of the joint each point moves with.
            points: (K, 3) world positions [m].

        Returns:
            (K, 3, n) array.
        """
        Jv, Jw = self._J_world[:3].T, self._J_world[3:].T  # (n, 3)
        # v_p = v_O + ω × p, with v_O the velocity of the point at the world origin.
        Jp = Jv[None] - np.cross(points[:, None, :], Jw[None])  # (K, n, 3)
        return Jp.transpose(0, 2, 1) * self.robot.supports[joints][:, None, :]

    @cached_property
    def manipulability_gradient(self) -> np.ndarray:
        """Exact ∇m [1/rad] (FORMULATION §6)."""
        return manipulability_gradient(self.J)

    def manipulability_at(self, q: np.ndarray) -> float:
        """m at another configuration, without touching this state's values."""
        return manipulability(_jacobian_at(self.robot, q))


def _jacobian_at(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    model, data = robot.model, robot.scratch_data
    return pin.computeFrameJacobian(model, data, q, robot.ee_frame_id, _LWA)


def numeric_manipulability_gradient(robot: RobotModel, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """∇m by central differences, as in the original work: 2n Jacobians (FORMULATION §6)."""
    eye = np.eye(len(q)) * h
    return np.array(
        [
            (manipulability(_jacobian_at(robot, q + e)) - manipulability(_jacobian_at(robot, q - e))) / (2 * h)
            for e in eye
        ]
    )


def manipulability_hessian(robot: RobotModel, q: np.ndarray, gradient: str, h: float = 1e-5) -> np.ndarray:
    """H_m = ∇²m, symmetric (FORMULATION §6).

    ``analytic``: central differences of the exact gradient (2n Jacobians);
    ``numeric``: the original work's second differences of m (4n² Jacobians).
    """
    n = len(q)
    eye = np.eye(n) * h
    if gradient == "analytic":
        cols = [
            (manipulability_gradient(_jacobian_at(robot, q + e)) - manipulability_gradient(_jacobian_at(robot, q - e)))
            / (2 * h)
            for e in eye
        ]
        H = np.array(cols)
    else:
        m = lambda x: manipulability(_jacobian_at(robot, x))  # noqa: E731
        H = np.array(
            [
                [(m(q + ei + ej) - m(q + ei - ej) - m(q - ei + ej) + m(q - ei - ej)) / (4 * h * h) for ej in eye]
                for ei in eye
            ]
        )
    return (H + H.T) / 2
