"""Obstacle shapes, closest points between them and the robot's capsules, and the gaze.

Spheres and capsules are handled in closed form, vectorised over all (body, obstacle)
pairs; boxes go through coal (docs/method.md §4). Distances are between surfaces [m];
negative when the shapes overlap.
"""

from __future__ import annotations

import math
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
        velocity: its own linear velocity v_2 [m/s] (docs/method.md §4).
        sweep: a capsule's sweep [m]: the capsule is the union of its translates by
            τ·sweep, τ ∈ [0, 1] (the person over the prediction horizon, docs/method.md §9).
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
    sweep: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @classmethod
    def from_dict(cls, spec: dict) -> Obstacle:
        """Builds an obstacle from its scenario form (docs/scenarios.md), already validated."""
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
            self.sweep,
        )

    @property
    def bounding_radius(self) -> float:
        """Radius of a sphere about ``center`` that contains the obstacle [m]."""
        if self.shape == "box":
            return float(np.linalg.norm(self.size) / 2)
        return float(np.linalg.norm(self.b - self.a) / 2 + self.radius)


# Rows of the differences d1 = b1 − a1, d2 = b2 − a2, r = a1 − a2 from the points [a1, b1, a2, b2].
_DIFFERENCES = np.array([[-1.0, 1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 1.0], [1.0, 0.0, -1.0, 0.0]])


def closest_points_segments(ends: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Parameters of the closest points between segments ``a1–b1`` and ``a2–b2``, vectorised over pairs.

    Ericson's clamped solution (Real-Time Collision Detection §5.1.9) written as three clamped
    projections: s on the first segment from the two lines' closest points, t on the second
    given s, then s given t. Degenerate segments (points) and parallel ones need no branch:
    their terms vanish, or any s the first step gives is corrected by the last.

    Args:
        ends: (K, 4, 3) the points a1, b1, a2, b2 of each pair [m].

    Returns:
        s, t: (K,) the closest points are a1 + s (b1 − a1) and a2 + t (b2 − a2).
    """
    D = _DIFFERENCES @ ends  # (K, 3, 3): d1, d2, r
    G = D @ D.transpose(0, 2, 1)  # their dot products
    aa, bb, cc, ee, ff = G[:, 0, 0], G[:, 0, 1], G[:, 0, 2], G[:, 1, 1], G[:, 1, 2]
    tiny = 1e-12
    s = np.minimum(np.maximum((bb * ff - cc * ee) / np.maximum(aa * ee - bb * bb, tiny), 0.0), 1.0)
    t = np.minimum(np.maximum((bb * s + ff) / np.maximum(ee, tiny), 0.0), 1.0)
    s = np.minimum(np.maximum((bb * t - cc) / np.maximum(aa, tiny), 0.0), 1.0)
    return s, t


def _segment_points(ends: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The closest points of segments ``a1–b1`` and ``a2–b2``, (K, 4, 3) → two (K, 3)."""
    s, t = closest_points_segments(ends)
    return ends[:, 0] + s[:, None] * (ends[:, 1] - ends[:, 0]), ends[:, 2] + t[:, None] * (ends[:, 3] - ends[:, 2])


def closest_points_swept(ends: np.ndarray, sweep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The closest points between segment ``a1–b1`` and the parallelogram swept by segment
    ``a2–b2`` along ``w``, {a2 + u (b2 − a2) + τ w : u, τ ∈ [0, 1]}, vectorised over pairs.

    The squared distance is a convex quadratic in (s, u, τ) on the unit cube: its minimum is 0
    where the segment crosses the parallelogram, and otherwise lies on a face of the cube. The
    faces are four segment–segment problems (the parallelogram's edges, τ = 0, 1 and u = 0, 1)
    and two point–parallelogram ones (s = 0, 1: an end's projection onto the plane, where it
    falls inside), all closed forms (docs/method.md §9).

    Args:
        ends: (K, 4, 3) the points a1, b1, a2, b2 of each pair [m].
        sweep: (K, 3) w [m].

    Returns:
        c1, c2: (K, 3) the closest points on the segment and on the parallelogram.
    """
    a1, b1, a2, b2 = ends[:, 0], ends[:, 1], ends[:, 2], ends[:, 3]
    w, d = sweep, b2 - a2
    edges = ((a2, b2), (a2 + w, b2 + w), (a2, a2 + w), (b2, b2 + w))
    candidates = [_segment_points(np.stack((a1, b1, p, q), axis=1)) for p, q in edges]
    normal = np.cross(d, w)
    dd, dw, ww = (np.einsum("ij,ij->i", x, y) for x, y in ((d, d), (d, w), (w, w)))
    area = np.einsum("ij,ij->i", normal, normal)  # = dd·ww − dw², the Gram determinant
    face = area > 1e-12 * dd * ww  # a parallelogram, not a segment
    det = np.where(face, area, 1.0)

    def inside(p):
        """(u, τ) of p's projection onto the plane, and whether it falls inside the parallelogram."""
        r = p - a2
        rd, rw = np.einsum("ij,ij->i", r, d), np.einsum("ij,ij->i", r, w)
        u, tau = (rd * ww - rw * dw) / det, (rw * dd - rd * dw) / det
        return a2 + u[:, None] * d + tau[:, None] * w, face & (u >= 0) & (u <= 1) & (tau >= 0) & (tau <= 1)

    for p in (a1, b1):
        projection, hit = inside(p)
        candidates.append((p, np.where(hit[:, None], projection, np.inf)))
    e = b1 - a1
    along = np.einsum("ij,ij->i", e, normal)
    crossing = face & (np.abs(along) > 1e-12 * np.sqrt(area * np.einsum("ij,ij->i", e, e)))
    s = np.einsum("ij,ij->i", a2 - a1, normal) / np.where(crossing, along, 1.0)
    x = a1 + s[:, None] * e
    _, hit = inside(x)
    hit &= crossing & (s >= 0) & (s <= 1)
    candidates.append((x, np.where(hit[:, None], x, np.inf)))
    c1, c2 = np.stack([c[0] for c in candidates]), np.stack([c[1] for c in candidates])  # (7, K, 3)
    with np.errstate(invalid="ignore"):
        best = np.argmin(np.nan_to_num(np.linalg.norm(c2 - c1, axis=2), nan=np.inf), axis=0)
    k = np.arange(len(ends))
    return c1[best, k], c2[best, k]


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


def capsule_pairs(ends: np.ndarray, radius: np.ndarray, obstacles: list[Obstacle], max_distance: float) -> Pairs:
    """Every (body, obstacle) pair closer than ``max_distance`` [m], with closest points.

    Spheres and capsules are handled in closed form, each kind vectorised over all its pairs;
    pairs are dropped on their distance, before their normals and surface points are formed.

    Args:
        ends: (B, 2, 3) the segment ends a, b of the robot capsules in the world [m].
        radius: (B,) robot capsule radii [m].
        obstacles: the obstacles.
        max_distance: pairs farther than this are dropped.
    """
    by_shape: dict[str, list[int]] = {"sphere": [], "capsule": [], "box": []}
    for i, obstacle in enumerate(obstacles):
        by_shape[obstacle.shape].append(i)
    parts = []
    for shape, ids in by_shape.items():
        if ids:
            part = _PAIRS_OF[shape](ends, radius, [obstacles[i] for i in ids], max_distance)
            part[1] = np.asarray(ids, int)[part[1]]  # index in the shape's list → index in ``obstacles``
            parts.append(part)
    if len(parts) == 1:
        return Pairs(*parts[0])
    if not parts:
        empty = np.zeros((0, 3))
        return Pairs(np.zeros(0, int), np.zeros(0, int), np.zeros(0), empty, empty, empty)
    return Pairs(*(np.concatenate(columns) for columns in zip(*parts)))


def _sphere_pairs(ends, radius, spheres: list[Obstacle], max_distance: float) -> list:
    """Every (capsule, sphere) pair in closed form: the closest point of a segment to a centre."""
    centres = np.array([o.a for o in spheres])
    sphere_radius = np.array([o.radius for o in spheres])
    a, axis = ends[:, 0], ends[:, 1] - ends[:, 0]
    to_centre = centres[None] - a[:, None]  # (B, O, 3)
    s = np.einsum("bok,bk->bo", to_centre, axis) / np.maximum(np.einsum("bk,bk->b", axis, axis), 1e-12)[:, None]
    s = np.minimum(np.maximum(s, 0.0), 1.0)
    offset = to_centre - s[..., None] * axis[:, None]  # from the closest point on each axis to the centre
    centre_distance = np.sqrt(np.einsum("bok,bok->bo", offset, offset))
    d = centre_distance - radius[:, None] - sphere_radius[None]
    bi, oi = np.nonzero(d <= max_distance)
    c1 = a[bi] + s[bi, oi, None] * axis[bi]
    return _surface_points(ends, radius, sphere_radius, bi, oi, c1, centres[oi], d[bi, oi], offset[bi, oi])


def _capsule_pairs(ends, radius, capsules: list[Obstacle], max_distance: float) -> list:
    """Every (capsule, capsule obstacle) pair: the closest points of two segments (of a segment
    and a parallelogram for a swept capsule)."""
    obstacle_ends = np.array([(o.a, o.b) for o in capsules])
    sweep = np.array([o.sweep for o in capsules])
    return _segment_pairs(ends, radius, obstacle_ends, np.array([o.radius for o in capsules]), max_distance, sweep)


def segment_pairs(ends, radius, other_ends, other_radius, max_distance: float = math.inf) -> Pairs:
    """Every pair of a robot capsule and another capsule (``other_ends`` (C, 2, 3), ``other_radius``
    (C,)) closer than ``max_distance`` [m], in closed form; ``Pairs.obstacle`` indexes the others."""
    return Pairs(*_segment_pairs(ends, radius, other_ends, other_radius, max_distance, np.zeros((len(other_ends), 3))))


def _segment_pairs(ends, radius, obstacle_ends, capsule_radius, max_distance: float, sweep) -> list:
    bi, oi = np.divmod(np.arange(len(radius) * len(obstacle_ends)), len(obstacle_ends))
    pair_ends = np.concatenate((ends[bi], obstacle_ends[oi]), axis=1)  # (K, 4, 3)
    c1, c2 = _segment_points(pair_ends)
    sweep = sweep[oi]
    swept = np.flatnonzero(sweep.any(axis=1))
    if len(swept):
        c1[swept], c2[swept] = closest_points_swept(pair_ends[swept], sweep[swept])
    offset = c2 - c1
    d = np.sqrt(np.einsum("ij,ij->i", offset, offset)) - radius[bi] - capsule_radius[oi]
    keep = np.flatnonzero(d <= max_distance)
    return _surface_points(ends, radius, capsule_radius, bi[keep], oi[keep], c1[keep], c2[keep], d[keep], offset[keep])


def _surface_points(ends, radius, obstacle_radius, bi, oi, c1, c2, d, offset) -> list:
    """Pairs columns from the closest points ``c1`` on robot axes and ``c2`` on obstacle axes.

    Args:
        bi, oi: (P,) the pairs' body and obstacle.
        c1, c2: (P, 3) closest points of the axes [m]; ``offset`` = c2 − c1.
        d: (P,) surface distance [m].
    """
    centre_distance = d + radius[bi] + obstacle_radius[oi]
    crossing = centre_distance <= 1e-9
    if crossing.any():  # the axes cross: any direction away from the body's axis will do
        offset[crossing] = c2[crossing] - ends[bi[crossing]].mean(axis=1)
        centre_distance[crossing] = np.linalg.norm(offset[crossing], axis=1)
        degenerate = crossing & (centre_distance <= 1e-9)
        offset[degenerate], centre_distance[degenerate] = (0.0, 0.0, 1.0), 1.0
    n = offset / centre_distance[:, None]
    return [bi, oi, d, c1 + radius[bi, None] * n, c2 - obstacle_radius[oi, None] * n, n]


def _box_pairs(ends, radius, boxes: list[Obstacle], max_distance: float) -> list:
    """Capsule-to-box pairs through coal, after a bounding-sphere cull."""
    a, b = ends[:, 0], ends[:, 1]
    mid = (a + b) / 2
    out = []
    for index, box in enumerate(boxes):
        reach = np.linalg.norm(b - a, axis=1) / 2 + radius + box.bounding_radius + max_distance
        candidates = np.flatnonzero(np.linalg.norm(mid - box.center, axis=1) <= reach)
        shape = coal.Box(*box.size)
        box_tf = coal.Transform3s(box.rotation, box.center)
        request = coal.DistanceRequest()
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
            out.append((body, index, d, p1, p2, np.asarray(n) / np.linalg.norm(n)))
    if not out:
        empty = np.zeros((0, 3))
        return [np.zeros(0, int), np.zeros(0, int), np.zeros(0), empty, empty, empty]
    return [np.array(column) for column in zip(*out)]


_PAIRS_OF = {"sphere": _sphere_pairs, "capsule": _capsule_pairs, "box": _box_pairs}


def _rotation_z_to(direction: np.ndarray) -> np.ndarray:
    """A rotation taking the z axis onto the unit vector ``direction``."""
    return pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), direction).toRotationMatrix()


@dataclass
class GazePoint:
    """The gaze point closest to the end effector (docs/method.md §7).

    Attributes:
        point: G* [m].
        distance: d_h [m].
        row: (3,) the row vector with ∇d_hᵀ = row · J_p.
    """

    point: np.ndarray
    distance: float
    row: np.ndarray


def closest_gaze_point(
    p_ee: np.ndarray, eye: np.ndarray, gaze: np.ndarray, model: str, half_angle: float = 0.0
) -> GazePoint:
    """Closest point of the gaze ray (``model='ray'``), line (``'line'``) or view cone (``'cone'``) to ``p_ee``.

    Args:
        p_ee: end-effector position P_e [m].
        eye: G1 [m].
        gaze: direction G2 − G1, any non-zero length.
        model: ``ray``, ``line`` or ``cone``.
        half_angle: the cone's half-angle θ [degrees], 0 ≤ θ < 90 (model ``cone``; 0 is the ray).
    """
    u = gaze / math.sqrt(gaze @ gaze)
    if model == "cone":
        return _closest_cone_point(p_ee, eye, u, math.radians(half_angle))
    along = float((p_ee - eye) @ u)
    behind = model == "ray" and along < 0
    point = eye if behind else eye + along * u
    offset = p_ee - point
    distance = math.sqrt(offset @ offset)
    if distance < 1e-12:
        return GazePoint(point, 0.0, np.zeros(3))
    n_h = offset / distance
    row = n_h if behind else n_h - (n_h @ u) * u  # n_hᵀ (I − u uᵀ)
    return GazePoint(point, distance, row)


def _closest_cone_point(p: np.ndarray, eye: np.ndarray, u: np.ndarray, theta: float) -> GazePoint:
    """The view cone's point closest to ``p``: the cone of apex ``eye``, unit axis ``u`` and
    half-angle ``theta`` [rad] (docs/method.md §8). With x = (p − eye)·u and ρ the distance to
    the axis: inside (x ≥ 0, ρ cos θ ≤ x sin θ) d = 0; where the apex is closest
    (x cos θ + ρ sin θ ≤ 0) d = ‖p − eye‖; elsewhere d = ρ cos θ − x sin θ, whose gradient is the
    unit normal cos θ e_ρ − sin θ u of the cone's surface."""
    w = p - eye
    along = float(w @ u)
    radial = w - along * u
    rho = math.sqrt(radial @ radial)
    cos, sin = math.cos(theta), math.sin(theta)
    if along >= 0 and rho * cos <= along * sin:
        return GazePoint(p.copy(), 0.0, np.zeros(3))
    if along * cos + rho * sin <= 0:
        distance = math.sqrt(w @ w)
        return GazePoint(eye.copy(), distance, w / distance)
    row = cos * radial / rho - sin * u
    distance = rho * cos - along * sin
    return GazePoint(p - distance * row, distance, row)


def view_angle(p: np.ndarray, eye: np.ndarray, gaze: np.ndarray) -> float:
    """The angle between the gaze and the direction from the eyes to ``p`` [degrees, 0…180] (docs/method.md §8)."""
    u = gaze / math.sqrt(gaze @ gaze)
    w = p - eye
    along = float(w @ u)
    radial = w - along * u
    return math.degrees(math.atan2(math.sqrt(radial @ radial), along))
