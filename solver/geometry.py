"""Obstacle shapes, closest points between them and the robot's capsules, and the gaze.

Spheres and capsules are handled in closed form, vectorised over all (body, obstacle)
pairs; boxes go through coal (FORMULATION §4). Distances are between surfaces [m];
negative when the shapes overlap.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import coal
import numpy as np
import pinocchio as pin


@dataclass
class Obstacle:
    """An obstacle in the world frame.

    A sphere is a capsule with ``a == b``; a box has ``center``, ``size`` and ``rotation``.

    Attributes:
        id: unique name.
        shape: ``sphere``, ``box`` or ``capsule``.
        a, b: segment ends of a sphere or capsule [m].
        radius: [m] (sphere, capsule).
        center, size, rotation: box centre [m], side lengths [m], rotation matrix.
        velocity: its own linear velocity v_2 [m/s] (FORMULATION §4).
    """

    id: str
    shape: str
    a: np.ndarray = field(default_factory=lambda: np.zeros(3))
    b: np.ndarray = field(default_factory=lambda: np.zeros(3))
    radius: float = 0.0
    center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    size: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @classmethod
    def from_dict(cls, spec: dict) -> Obstacle:
        """Builds an obstacle from its scenario form (SCENARIO.md), already validated."""
        velocity = np.asarray(spec.get("velocity", [0.0, 0.0, 0.0]), float)
        shape = spec["shape"]
        if shape == "sphere":
            c = np.asarray(spec["center"], float)
            return cls(spec["id"], shape, a=c, b=c.copy(), radius=float(spec["radius"]), center=c, velocity=velocity)
        if shape == "capsule":
            a, b = np.asarray(spec["a"], float), np.asarray(spec["b"], float)
            return cls(spec["id"], shape, a=a, b=b, radius=float(spec["radius"]), center=(a + b) / 2, velocity=velocity)
        w, x, y, z = spec.get("orientation", [1.0, 0.0, 0.0, 0.0])
        rotation = pin.Quaternion(w, x, y, z).normalized().toRotationMatrix()
        center = np.asarray(spec["center"], float)
        return cls(
            spec["id"], shape, center=center, size=np.asarray(spec["size"], float), rotation=rotation, velocity=velocity
        )

    def moved(self, dt: float) -> Obstacle:
        """The obstacle after moving at its own velocity for ``dt`` [s]."""
        step = self.velocity * dt
        return Obstacle(
            self.id,
            self.shape,
            self.a + step,
            self.b + step,
            self.radius,
            self.center + step,
            self.size,
            self.rotation,
            self.velocity,
        )

    @property
    def bounding_radius(self) -> float:
        """Radius of a sphere about ``center`` that contains the obstacle [m]."""
        if self.shape == "box":
            return float(np.linalg.norm(self.size) / 2)
        return float(np.linalg.norm(self.b - self.a) / 2 + self.radius)


def closest_points_segments(a1, b1, a2, b2):
    """Closest points between segments ``a1–b1`` and ``a2–b2``, vectorised over rows.

    Args:
        a1, b1, a2, b2: (K, 3) segment ends [m].

    Returns:
        c1, c2: (K, 3) closest points on the first and second segments.
    """
    d1, d2, r = b1 - a1, b2 - a2, a1 - a2
    aa = np.einsum("ij,ij->i", d1, d1)
    ee = np.einsum("ij,ij->i", d2, d2)
    ff = np.einsum("ij,ij->i", d2, r)
    cc = np.einsum("ij,ij->i", d1, r)
    bb = np.einsum("ij,ij->i", d1, d2)
    tiny = 1e-12
    denom = aa * ee - bb * bb
    # Ericson, Real-Time Collision Detection §5.1.9, with the degenerate cases folded in.
    s = np.where(denom > tiny, np.clip((bb * ff - cc * ee) / np.maximum(denom, tiny), 0, 1), 0.0)
    s = np.where(aa > tiny, s, 0.0)
    t = np.where(ee > tiny, (bb * s + ff) / np.maximum(ee, tiny), 0.0)
    s_low = np.where(aa > tiny, np.clip(-cc / np.maximum(aa, tiny), 0, 1), 0.0)
    s_high = np.where(aa > tiny, np.clip((bb - cc) / np.maximum(aa, tiny), 0, 1), 0.0)
    s = np.where(t < 0, s_low, np.where(t > 1, s_high, s))
    t = np.clip(t, 0, 1)
    return a1 + s[:, None] * d1, a2 + t[:, None] * d2


@dataclass
class Pairs:
    """Closest-point data of the (body, obstacle) pairs within the influence distance.

    Attributes:
        body, obstacle: (P,) indices of the robot capsule and of the obstacle.
        distance: (P,) surface distance d [m].
        p_robot, p_obstacle: (P, 3) closest points on the body and on the obstacle [m].
        normal: (P, 3) unit vector n from the robot to the obstacle.
    """

    body: np.ndarray
    obstacle: np.ndarray
    distance: np.ndarray
    p_robot: np.ndarray
    p_obstacle: np.ndarray
    normal: np.ndarray

    def __len__(self) -> int:
        return len(self.distance)


def _unit(vectors: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(vectors, axis=1, keepdims=True)
    return np.where(norms > 1e-9, vectors / np.maximum(norms, 1e-9), fallback)


def capsule_pairs(a, b, radius, obstacles: list[Obstacle], max_distance: float) -> Pairs:
    """Every (body, obstacle) pair closer than ``max_distance`` [m], with closest points.

    Args:
        a, b: (B, 3) robot capsule segment ends in the world [m].
        radius: (B,) robot capsule radii [m].
        obstacles: the obstacles.
        max_distance: pairs farther than this are dropped before anything else is done.
    """
    n_bodies = len(radius)
    rows = []
    round_ids = [i for i, o in enumerate(obstacles) if o.shape != "box"]
    if round_ids:
        oa = np.array([obstacles[i].a for i in round_ids])
        ob = np.array([obstacles[i].b for i in round_ids])
        orad = np.array([obstacles[i].radius for i in round_ids])
        bi, oi = np.divmod(np.arange(n_bodies * len(round_ids)), len(round_ids))
        c1, c2 = closest_points_segments(a[bi], b[bi], oa[oi], ob[oi])
        centre_distance = np.linalg.norm(c2 - c1, axis=1)
        d = centre_distance - radius[bi] - orad[oi]
        keep = d <= max_distance
        bi, oi, c1, c2, d = bi[keep], oi[keep], c1[keep], c2[keep], d[keep]
        # Where the segments cross, any direction away from the body's axis will do.
        fallback = _unit(c2 - (a[bi] + b[bi]) / 2, np.array([0.0, 0.0, 1.0]))
        n = _unit(c2 - c1, fallback)
        rows.append((bi, np.array(round_ids)[oi], d, c1 + radius[bi, None] * n, c2 - orad[oi, None] * n, n))
    for i, obstacle in enumerate(obstacles):
        if obstacle.shape == "box":
            rows.append(_box_pairs(a, b, radius, obstacle, i, max_distance))
    if not rows:
        empty = np.zeros((0, 3))
        return Pairs(np.zeros(0, int), np.zeros(0, int), np.zeros(0), empty, empty, empty)
    return Pairs(*(np.concatenate(parts) for parts in zip(*rows)))


def _box_pairs(a, b, radius, box: Obstacle, index: int, max_distance: float):
    """Capsule-to-box pairs through coal, after a bounding-sphere cull."""
    mid = (a + b) / 2
    reach = np.linalg.norm(b - a, axis=1) / 2 + radius + box.bounding_radius + max_distance
    candidates = np.flatnonzero(np.linalg.norm(mid - box.center, axis=1) <= reach)
    shape = coal.Box(*box.size)
    box_tf = coal.Transform3s(box.rotation, box.center)
    request, out = coal.DistanceRequest(), []
    for body in candidates:
        axis = b[body] - a[body]
        length = float(np.linalg.norm(axis))
        capsule = coal.Capsule(float(radius[body]), length)
        rotation = _rotation_z_to(axis / length) if length > 1e-9 else np.eye(3)
        result = coal.DistanceResult()
        d = coal.distance(capsule, coal.Transform3s(rotation, mid[body]), shape, box_tf, request, result)
        if d > max_distance:
            continue
        p1, p2 = result.getNearestPoint1(), result.getNearestPoint2()
        n = result.normal if d <= 1e-9 else (p2 - p1) / d
        out.append((body, d, p1, p2, np.asarray(n) / np.linalg.norm(n)))
    if not out:
        empty = np.zeros((0, 3))
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0), empty, empty, empty
    body, d, p1, p2, n = map(np.array, zip(*out))
    return body, np.full(len(body), index), d, p1, p2, n


def _rotation_z_to(direction: np.ndarray) -> np.ndarray:
    """A rotation taking the z axis onto the unit vector ``direction``."""
    return pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), direction).toRotationMatrix()


@dataclass
class GazePoint:
    """The gaze point closest to the end effector (FORMULATION §7).

    Attributes:
        point: G* [m].
        distance: d_h [m].
        row: (3,) the row vector with ∇d_hᵀ = row · J_p.
    """

    point: np.ndarray
    distance: float
    row: np.ndarray


def closest_gaze_point(p_ee: np.ndarray, eye: np.ndarray, gaze: np.ndarray, model: str) -> GazePoint:
    """Closest point of the gaze ray (``model='ray'``) or line (``'line'``) to ``p_ee``.

    Args:
        p_ee: end-effector position P_e [m].
        eye: G1 [m].
        gaze: direction G2 − G1, any non-zero length.
        model: ``ray`` or ``line``.
    """
    u = gaze / np.linalg.norm(gaze)
    along = float((p_ee - eye) @ u)
    behind = model == "ray" and along < 0
    point = eye if behind else eye + along * u
    offset = p_ee - point
    distance = float(np.linalg.norm(offset))
    if distance < 1e-12:
        return GazePoint(point, 0.0, np.zeros(3))
    n_h = offset / distance
    row = n_h if behind else n_h - (n_h @ u) * u  # n_hᵀ (I − u uᵀ)
    return GazePoint(point, distance, row)
