"""Strict tracking of the offline trajectory (FORMULATION §1, §2, §5)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from solver.kinematics import KinematicState
from solver.params import Parameter
from solver.qp import Layout, QpBlock
from solver.terms.base import Period, Term


def task_velocity(state: KinematicState, target: pin.SE3, dt: float) -> np.ndarray:
    """ṙ = [(P_d − P_e)/T; log(R_d R_eᵀ)/T]: reach the next sample from where the EE is."""
    v = (target.translation - state.p_ee) / dt
    w = pin.log3(target.rotation @ state.R_ee.T) / dt
    return np.concatenate([v, w])


class Tracking(Term):
    """J qd = ṙ (− δ with relaxation), with the joint-velocity cost ½ qdᵀ Q qd."""

    section = ""
    doc = "Follow the offline trajectory exactly; Q = q_weight·I weighs joint velocities."
    parameters = [
        Parameter("q_weight", 1.0, "weight of the joint-velocity cost ½ q_weight ‖qd‖² [s²/rad²]", 1e-6, 1e6, log=True),
    ]

    def block(self, state: KinematicState, period: Period, layout: Layout) -> QpBlock:
        H, _ = layout.cost()
        H[layout.qd, layout.qd] = self.values["q_weight"] * np.eye(layout.nv)
        A = layout.rows(6)
        A[:, layout.qd] = state.J
        if "relaxation" in layout:
            A[:, layout["relaxation"]] = np.eye(6)
        return QpBlock(H=H, A=A, b=task_velocity(state, period.target, period.dt))
