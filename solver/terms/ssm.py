"""Speed and separation monitoring (ISO/TS 15066): keep the robot far enough from the person to
stop in time (docs/method.md §10).

Every period, for every pair of a robot capsule and a part of the person's body (where the
person is now), with d the pair's distance, n its unit normal from the robot to the person and
v_h the person's speed toward the robot, the robot's speed toward the person nᵀ J_p qd may not
exceed v_max(d), the speed at which the protective separation distance S_p equals d. The task
(ṙ and the trajectory's clock) is slowed so that it asks for at most a fraction of v_max by
itself, and stopped where even v_r = 0 leaves no margin.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from solver.geometry import Pairs, segment_pairs
from solver.kinematics import KinematicState
from solver.least_squares import least_norm
from solver.params import Parameter
from solver.qp import Layout, QpBlock
from solver.terms.base import Human, Period, Term
from solver.terms.collision import approach_rows
from solver.terms.tracking import held_slack, task_rows

HEADROOM = 0.9  # the task's own approach speed stays within this fraction of v_max; the rows keep the rest
SPEED_FLOOR = 0.1  # [m/s] the scale compares v_max with the task's approach speed, but with no less than this
RESUME_TIME = 0.5  # [s] the scale rises from 0 to 1 in no less than this (falling, it is never held back)


def protective_distance(
    v_r: np.ndarray | float, v_h: np.ndarray | float, values: dict[str, Any], estimated: float = 0.0
) -> np.ndarray:
    """S_p = v_h·(T_r + v_r/a) + v_r·T_r + v_r²/(2a) + C + Z [m], with v_r clipped at 0 (moving away
    counts as still) (docs/method.md §10).

    Args:
        v_r: the robot's speed toward the person [m/s].
        v_h: the person's speed toward the robot [m/s].
        values: the ``ssm`` section (``reaction_time`` T_r, ``deceleration`` a, ``intrusion`` C,
            ``uncertainty`` Z).
        estimated: the estimate's own position uncertainty, added to Z [m] (docs/method.md §10.2).
    """
    v_r = np.maximum(v_r, 0.0)
    t_r, a = values["reaction_time"], values["deceleration"]
    z = values["uncertainty"] + estimated
    return v_h * (t_r + v_r / a) + v_r * t_r + v_r**2 / (2 * a) + values["intrusion"] + z


def allowed_speed(distance: np.ndarray, v_h: np.ndarray, values: dict[str, Any], estimated: float = 0.0) -> np.ndarray:
    """v_max(d) ≥ 0: the robot speed toward the person at which S_p = d, the root of
    v²/(2a) + v·(T_r + v_h/a) + (v_h·T_r + C + Z − d) = 0; 0 where even v_r = 0 gives S_p ≥ d
    (docs/method.md §10); ``estimated`` is added to Z as in :func:`protective_distance`."""
    t_r, a = values["reaction_time"], values["deceleration"]
    b = t_r + v_h / a
    margin = distance - v_h * t_r - values["intrusion"] - values["uncertainty"] - estimated  # d − S_p(0)
    # 2·margin / (b + √(b² + 2·margin/a)): the positive root, without cancellation
    # (divided only where margin > 0: with T_r = v_h = 0 the denominator is 0 elsewhere)
    denominator = b + np.sqrt(b * b + 2 * np.maximum(margin, 0.0) / a)
    return np.divide(2 * margin, denominator, out=np.zeros(np.broadcast(margin, denominator).shape), where=margin > 0)


@dataclass
class Separation:
    """The robot and the person at one configuration (docs/method.md §10).

    Attributes:
        pairs: every (robot capsule, body part) pair: ``pairs.obstacle`` indexes the parts of
            ``Human.figure().capsules()``; distances, closest points, normals n (robot → person).
        human_speed: (P,) v_h per pair: the fastest approach of any point of the pair's body part,
            −nᵀ v_part + spread, at least 0, from the measured velocities, or ``ssm.human_speed``
            when they are not measured [m/s].
        allowed: (P,) v_max(d) per pair [m/s].
        rows: (P, n) nᵀ J_p(q, p_robot): the robot's speed toward the person per unit of qd.
        closest: index of the pair with the smallest distance.
        estimated: the person's position uncertainty added to Z [m] (``Human.uncertainty``).
    """

    pairs: Pairs
    human_speed: np.ndarray
    allowed: np.ndarray
    rows: np.ndarray
    closest: int
    estimated: float = 0.0

    @property
    def distance(self) -> float:
        """S: the smallest robot–person distance [m]."""
        return float(self.pairs.distance[self.closest])

    def approach(self, qd: np.ndarray) -> float:
        """v_r: the speed at which the closest robot point moves toward the person under ``qd`` [m/s]."""
        return float(self.rows[self.closest] @ qd)

    def protective(self, qd: np.ndarray, values: dict[str, Any]) -> float:
        """S_p at the closest pair under ``qd`` [m]."""
        return float(protective_distance(self.approach(qd), self.human_speed[self.closest], values, self.estimated))

    def keep_out(self, values: dict[str, Any]) -> np.ndarray:
        """(P,) how much farther each pair is than S_p at rest, d − S_p(v_r = 0) [m]: the person is
        inside the keep-out distance where one is ≤ 0 (docs/method.md §10.1)."""
        return self.pairs.distance - protective_distance(0.0, self.human_speed, values, self.estimated)


def separation(state: KinematicState, human: Human, values: dict[str, Any]) -> Separation:
    """The robot at ``state`` against the person where they are now (``values``: the ``ssm`` section)."""
    parts = human.figure().capsules()
    pairs = segment_pairs(state.capsule_ends, state.robot.capsule_radii, parts.ends, parts.radius)
    if parts.velocity is None:
        v_h = np.full(len(pairs), values["human_speed"])
    else:
        part = pairs.obstacle
        v_h = np.maximum(-np.einsum("pi,pi->p", pairs.normal, parts.velocity[part]) + parts.spread[part], 0.0)
    rows = approach_rows(state, pairs)
    estimated = human.uncertainty
    allowed = allowed_speed(pairs.distance, v_h, values, estimated)
    return Separation(pairs, v_h, allowed, rows, int(np.argmin(pairs.distance)), estimated)


class SpeedSeparation(Term):
    """S ≥ S_p(v_r) between the robot and the person, by the task's time scale and one row per close pair."""

    section = "ssm"
    doc = "Slow the robot as it nears the person and stop it while it could not stop in time (ISO/TS 15066)."
    parameters = [
        Parameter("enabled", False, "whether the robot keeps the protective separation distance to the person"),
        Parameter(
            "human_speed",
            1.6,
            "v_h: the person's speed toward the robot when it is not measured [m/s]",
            0.0,
            10.0,
            unit="m/s",
        ),
        Parameter(
            "reaction_time",
            0.1,
            "T_r: sensing, computing and the robot's latency; also the person's prediction horizon [s]",
            0.0,
            2.0,
            unit="s",
        ),
        Parameter("deceleration", 2.0, "a: the robot's braking at a point [m/s²]", 0.05, 50.0, log=True, unit="m/s²"),
        Parameter("intrusion", 0.0, "C: how far a body part may reach past the body model [m]", 0.0, 2.0, unit="m"),
        Parameter("uncertainty", 0.05, "Z: position uncertainty of the person and the robot [m]", 0.0, 1.0, unit="m"),
    ]

    def monitor(self, state: KinematicState, period: Period) -> Separation | None:
        """This period's separation, or None when monitoring is off, there is no person, or the
        kinematics are not finite (a joint without a reading: the period brakes, docs/method.md §12)."""
        if not self.values["enabled"] or period.human is None or not np.isfinite(state.capsule_ends).all():
            return None
        return separation(state, period.human, self.values)

    def time_scale(self, watch: Separation, state: KinematicState, period: Period, previous: float) -> float:
        """The factor s ∈ [0, 1] on the task and the trajectory's clock (docs/method.md §10).

        With qd_t = J⁺(ṙ − h) the least-norm joint velocity of the path's own motion (h: the slack that
        holds today's deviation, docs/method.md §5.1), each pair's approach
        speed under it, v_t = nᵀ J_p qd_t, may use HEADROOM of v_max:
        s = min over pairs of HEADROOM·v_max / max(v_t, SPEED_FLOOR), clipped to [0, 1]; it is 0
        where v_max = 0, whatever the direction. It falls as fast as that asks and rises by at most
        T/RESUME_TIME per period from ``previous``, the last period's s.
        """
        J, r_dot = task_rows(state, period)
        if period.references:  # the path's own velocity: a relaxed deviation held is no approach
            r_dot = r_dot - held_slack(state, period)
        task = least_norm(J, r_dot, rcond=1e-10) if np.isfinite(J).all() and np.isfinite(r_dot).all() else None
        if task is None or not np.isfinite(watch.allowed).all() or not np.isfinite(watch.rows).all():
            return 0.0
        speeds = np.maximum(watch.rows @ task, SPEED_FLOOR)
        target = min(float(np.min(HEADROOM * watch.allowed / speeds)), 1.0)
        return max(min(target, previous + period.dt / RESUME_TIME), 0.0)

    def block(self, state: KinematicState, period: Period, layout: Layout) -> QpBlock | None:
        """nᵀ J_p qd ≤ v_max(d) for every pair whose v_max the robot could exceed within the period's box."""
        watch = period.separation
        if watch is None:
            return None
        lower, upper = period.qd_lower, period.qd_upper
        reach = np.maximum(watch.rows * lower, watch.rows * upper).sum(axis=1)  # fastest approach in the box
        keep = np.flatnonzero(watch.allowed < reach)
        info = {"separation": watch}
        if not len(keep):
            return QpBlock(info=info)
        return QpBlock(C={"qd": watch.rows[keep]}, u=watch.allowed[keep], info=info)
