"""One period's kinematics: end-effector poses and Jacobians, manipulability and its derivatives.

Everything a term needs about the robot at ``q`` is computed here once per period; what only
some terms need (m, ∇m) is computed on first use.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, cached_property

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dposv

from solver.robot import RobotModel

_LWA = pin.LOCAL_WORLD_ALIGNED


def manipulability(J: np.ndarray) -> float:
    """Yoshikawa's index m = sqrt(det(J Jᵀ)) (docs/method.md §6)."""
    return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))


def _gram_solve(J: np.ndarray) -> tuple[float, np.ndarray | None]:
    """m and Y = (J Jᵀ)⁻¹ J = J⁺ᵀ from one Cholesky factorisation of J Jᵀ.

    m is the product of the factor's diagonal; (0, None) where J Jᵀ is not positive definite.
    """
    factor, Y, info = dposv(J @ J.T, J)
    if info != 0:
        return 0.0, None
    return float(factor.diagonal().prod()), Y


# Rows of X = [J; Y]: v 0:3, ω 3:6, y_v 6:9, y_ω 9:12 (J_j = [v_j; ω_j], Y_j = [y_v,j; y_ω,j]).
# The column-wise cross products v × y_v, ω × y_ω and y_v × ω, with a × b = a₊ b₋ − a₋ b₊
# where ₊ and ₋ shift the components by +1 and −1, are X[_LEFT] * X[_RIGHT], halves subtracted.
_SHIFT_UP, _SHIFT_DOWN = np.array([1, 2, 0]), np.array([2, 0, 1])
_A_ROWS, _B_ROWS = np.array([[0], [3], [6]]), np.array([[6], [9], [3]])
_LEFT = np.concatenate([(_A_ROWS + _SHIFT_UP).ravel(), (_A_ROWS + _SHIFT_DOWN).ravel()])
_RIGHT = np.concatenate([(_B_ROWS + _SHIFT_DOWN).ravel(), (_B_ROWS + _SHIFT_UP).ravel()])


@cache
def _on_or_above_diagonal(n: int) -> np.ndarray:
    """Mask [i, j] = j ≥ i."""
    return np.triu(np.ones((n, n), bool))


def manipulability_gradient(J: np.ndarray, m: float | None = None, Y: np.ndarray | None = None) -> np.ndarray:
    """Exact ∇m: ∂m/∂q_i = m · trace(J⁺ ∂J/∂q_i) (docs/method.md §6, Park).

    For a chain of 1-DoF joints ∂J/∂q_i comes from J alone (Haviland & Corke 2023): with
    column J_j = [v_j; ω_j] at the EE in world axes, ∂J_j/∂q_i = [ω_i × v_j; ω_i × ω_j] for
    i ≤ j and [ω_j × v_i; 0] for i > j. With Y = J⁺ᵀ and the triple product the trace is

        Σ_{j ≥ i} ω_i · (v_j × y_v,j + ω_j × y_ω,j) + Σ_{j < i} v_i · (y_v,j × ω_j),

    two n×n products instead of the n×6×n tensor ∂J/∂q. A prismatic joint's column has ω_j = 0
    and the same formulas hold. Columns of joints that do not move the EE are zero in J and
    contribute nothing.

    Args:
        J: 6×n EE Jacobian.
        m, Y: m(J) and J⁺ᵀ, if the caller has them (from :func:`_gram_solve`).
    """
    if Y is None:
        m, Y = _gram_solve(J)
    if Y is None or m < 1e-12:
        return np.zeros(J.shape[1])
    X = np.vstack((J, Y))
    products = (X[_LEFT] * X[_RIGHT]).reshape(2, 3, 3, -1)
    crosses = products[0] - products[1]  # (3 pairs, 3, n)
    ahead = J[3:].T @ (crosses[0] + crosses[1])  # [i, j] = ω_i · (v_j × y_v,j + ω_j × y_ω,j)
    behind = J[:3].T @ crosses[2]  # [i, j] = v_i · (y_v,j × ω_j)
    return m * np.where(_on_or_above_diagonal(J.shape[1]), ahead, behind).sum(axis=1)


@dataclass
class EndEffector:
    """One end-effector frame at the current configuration.

    Attributes:
        p: position [m].
        R: rotation.
        J: 6×n Jacobian, LOCAL_WORLD_ALIGNED at the frame's origin.
    """

    p: np.ndarray
    R: np.ndarray
    J: np.ndarray


class KinematicState:
    """The robot's kinematics at one configuration.

    Args:
        robot: the model; its Pinocchio data is overwritten.
        q: configuration [rad].

    Attributes:
        q: the configuration [rad].
        end_effectors: every frame of ``robot.ee_frames``, in that order.
        p_ee [m], R_ee, J: the first end effector's (the one manipulability and gaze act on).
        capsule_ends: (B, 2, 3) the ends a, b of every robot collision capsule in the world [m].
        capsule_a, capsule_b: (B, 3) views of them.
    """

    def __init__(self, robot: RobotModel, q: np.ndarray):
        self.robot = robot
        self.q = np.array(q, float)
        model, data = robot.model, robot.data
        pin.computeJointJacobians(model, data, self.q)
        self.end_effectors = []
        for frame_id in robot.ee_frame_ids:
            pose = pin.updateFramePlacement(model, data, frame_id)
            J = pin.getFrameJacobian(model, data, frame_id, _LWA)
            self.end_effectors.append(EndEffector(pose.translation.copy(), pose.rotation.copy(), J))
        first = self.end_effectors[0]
        self.p_ee, self.R_ee, self.J = first.p, first.R, first.J
        self._J_world = data.J.copy()  # spatial axes at the world origin, for point Jacobians
        joint_placements = np.array([M.np for M in data.oMi.tolist()])[robot.capsule_ends_joints, :3]
        ends = np.einsum("kij,kj->ki", joint_placements, robot.capsule_ends_joint)  # (2B, 3)
        self.capsule_ends = ends.reshape(-1, 2, 3)
        self.capsule_a, self.capsule_b = self.capsule_ends[:, 0], self.capsule_ends[:, 1]

    def point_jacobians(self, joints: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Translational Jacobians J_p(q, p) of world points moving with given joints.

        Args:
            joints: (K,) index of the joint each point moves with.
            points: (K, 3) world positions [m].

        Returns:
            (K, 3, n) array.
        """
        # v_p = v_O + ω × p = v_O − [p]× ω, with v_O the velocity of the point at the world origin.
        skew = np.zeros((len(points), 3, 3))
        skew[:, [2, 0, 1], [1, 2, 0]] = points
        skew[:, [1, 2, 0], [2, 0, 1]] = -points
        Jp = self._J_world[:3] - skew @ self._J_world[3:]  # (K, 3, n)
        return Jp * self.robot.supports[joints][:, None, :]

    @cached_property
    def _gram(self) -> tuple[float, np.ndarray | None]:
        return _gram_solve(self.J)

    @property
    def m(self) -> float:
        """Manipulability index of the first end effector (docs/method.md §6)."""
        return self._gram[0]

    @cached_property
    def manipulability_gradient(self) -> np.ndarray:
        """Exact ∇m [1/rad] (docs/method.md §6)."""
        return manipulability_gradient(self.J, *self._gram)

    def manipulability_at(self, q: np.ndarray) -> float:
        """m at another configuration, without touching this state's values."""
        return manipulability(_jacobian_at(self.robot, q))


def _jacobian_at(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    model, data = robot.model, robot.scratch_data
    return pin.computeFrameJacobian(model, data, q, robot.ee_frame_id, _LWA)


def numeric_manipulability_gradient(robot: RobotModel, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """∇m by central differences, as in the original work: 2n Jacobians (docs/method.md §6)."""
    eye = np.eye(len(q)) * h
    return np.array(
        [
            (manipulability(_jacobian_at(robot, q + e)) - manipulability(_jacobian_at(robot, q - e))) / (2 * h)
            for e in eye
        ]
    )


def manipulability_hessian(robot: RobotModel, q: np.ndarray, gradient: str, h: float = 1e-5) -> np.ndarray:
    """H_m = ∇²m, symmetric (docs/method.md §6).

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
