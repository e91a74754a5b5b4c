"""Human awareness: keep the end effector near the person's gaze or in their view cone (docs/method.md §7, §8)."""

from __future__ import annotations

import numpy as np

from solver.geometry import closest_gaze_point
from solver.kinematics import KinematicState
from solver.params import Parameter
from solver.qp import Layout, QpBlock
from solver.terms.base import Period, Term

SLACK_BOUND = 1e3  # δ_h⁺ [m]: loose, the slack's cost keeps it small


class HumanAwareness(Term):
    """Linear: cost β δ_h, T ∇d_hᵀ qd − δ_h ≤ 0 (in the column w = β δ_h). Quadratic: cost ½ β δ_h²,
    T ∇d_hᵀ qd − δ_h = −d_h."""

    section = "human"
    doc = "Keep the end effector close to where the person looks, so they can see what it does."
    parameters = [
        Parameter("beta", 0.0, "weight β of the gaze-distance objective (0 turns it off)", 0.0, 1e7, log=True),
        Parameter(
            "approach",
            "quadratic",
            "linear: reward approaching the gaze; quadratic: penalise the distance",
            choices=("linear", "quadratic"),
        ),
        Parameter(
            "model",
            "ray",
            "ray: the gaze starts at the eyes; line: the papers' infinite line; cone: the view cone around the ray",
            choices=("ray", "line", "cone"),
        ),
        Parameter(
            "half_angle",
            15.0,
            "the view cone's half-angle, model cone [degrees]",
            0.0,
            89.0,
            unit="°",
            slider=(5.0, 45.0),
        ),
    ]

    def active(self, period: Period) -> bool:
        return self.values["beta"] > 0 and period.human is not None and period.secondary

    def reserve(self, period: Period, layout: Layout) -> None:
        if self.active(period):
            layout.add("gaze", 1)

    def block(self, state: KinematicState, period: Period, layout: Layout) -> QpBlock | None:
        if not self.active(period):
            return None
        v, dt = self.values, period.dt
        gaze = closest_gaze_point(state.p_ee, period.human.eye, period.human.gaze, v["model"], v["half_angle"])
        row = dt * (gaze.row @ state.J[:3])[None]
        info = {"gaze_point": gaze.point, "gaze_distance": gaze.distance}
        if v["approach"] == "linear":
            # The column holds w = β δ_h, the cost in its own units: the same problem, but the
            # column's dual residual is 1 − z/β where it was β − z (z the row's multiplier, β at
            # the solution), so ProxQP's absolute tolerance (1e-9) is relative to β there. With
            # the cost β on δ_h itself it took up to 3,600 iterations a period at β ≈ 4,000 and
            # stopped early elsewhere (docs/method.md §7).
            beta = v["beta"]
            return QpBlock(
                g={"gaze": 1.0},
                C={"qd": row, "gaze": -1.0 / beta},
                u=np.zeros(1),
                lower={"gaze": -beta * gaze.distance},
                upper={"gaze": beta * SLACK_BOUND},
                info=info,
            )
        return QpBlock(
            H={"gaze": v["beta"]},
            A={"qd": row, "gaze": -1.0},
            b=np.array([-gaze.distance]),
            lower={"gaze": 0.0},
            upper={"gaze": SLACK_BOUND},
            info=info,
        )
