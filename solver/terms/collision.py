"""Collision avoidance: the distance damper (docs/method.md §4)."""

from __future__ import annotations

import numpy as np

from solver.errors import ScenarioError
from solver.geometry import Pairs, capsule_pairs
from solver.kinematics import KinematicState
from solver.params import Parameter
from solver.qp import Layout, QpBlock
from solver.terms.base import Period, Term


def robot_pairs(state: KinematicState, obstacles, max_distance: float) -> Pairs:
    """(body, obstacle) pairs of the robot at ``state`` closer than ``max_distance`` [m]."""
    return capsule_pairs(state.capsule_ends, state.robot.capsule_radii, obstacles, max_distance)


def approach_rows(state: KinematicState, pairs: Pairs) -> np.ndarray:
    """(P, n) nᵀ J_p(q, p_robot): the speed at which each pair's robot point moves toward the
    other shape, per unit of qd (docs/method.md §4)."""
    joints = state.robot.capsule_joints[pairs.body]
    return np.einsum("pi,pin->pn", pairs.normal, state.point_jacobians(joints, pairs.p_robot))


class CollisionAvoidance(Term):
    """nᵀ J_p(q, p1) qd ≤ ξ (d − d_s)/(d_i − d_s) + nᵀ v_2 for every pair within d_i."""

    section = "collision"
    doc = "Keep every robot body at least d_s from every obstacle, slowing the approach from d_i."
    parameters = [
        Parameter("enabled", True, "whether the distance constraints are imposed"),
        Parameter(
            "d_i", 0.15, "influence distance d_i: pairs closer than this are constrained [m]", 1e-3, 2.0, unit="m"
        ),
        Parameter("d_s", 0.05, "security distance d_s: the distance never goes below it [m]", 0.0, 1.0, unit="m"),
        Parameter("xi", 1.0, "approach gain ξ: speed allowed at d_i [m/s]", 1e-3, 100.0, log=True, unit="m/s"),
    ]

    def check(self, values):
        if values["d_s"] >= values["d_i"]:
            raise ScenarioError(
                "collision.d_s", f"must be below collision.d_i (got d_s={values['d_s']}, d_i={values['d_i']})"
            )

    def block(self, state: KinematicState, period: Period, layout: Layout) -> QpBlock | None:
        v = self.values
        if not v["enabled"] or not period.obstacles:
            return None
        pairs = robot_pairs(state, period.obstacles, v["d_i"])
        if not len(pairs):
            return QpBlock(info={"pairs": pairs})
        rows = approach_rows(state, pairs)
        v2 = np.array([period.obstacles[i].velocity for i in pairs.obstacle])
        u = v["xi"] * (pairs.distance - v["d_s"]) / (v["d_i"] - v["d_s"]) + np.einsum("pi,pi->p", pairs.normal, v2)
        return QpBlock(C={"qd": rows}, u=u, info={"pairs": pairs})
