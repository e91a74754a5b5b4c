"""The person in the 3D scene: its body's capsules, a face looking along the gaze, the gaze ray
and view cone, the estimate the controller sees, and the gizmos that move the person and turn
the gaze."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh
import viser
import viser.transforms as vtf

from app.view.gizmos import IDENTITY, X_AXIS, Z_AXIS, Gizmos, move, rotation_from_z
from app.view.overlays import LINE_THICKNESS, add_lines
from solver.person import PARTS, Capsules

_SKIN_COLOR = (214, 140, 100)
_SHIRT_COLOR = (60, 105, 170)
_KEEP_OUT_COLOR = (225, 70, 55)  # a stale person: the keep-out volume the robot avoids
_PART_NAMES = tuple(part[0] for part in PARTS)
# The person's colours, part by part: skin where a coworker in short sleeves shows it.
_PART_COLORS = np.array(
    [_SKIN_COLOR if name.startswith(("head", "neck", "forearm")) else _SHIRT_COLOR for name in _PART_NAMES], np.uint8
)
_GAZE_COLOR = (0, 170, 200)
_GAZE_RAY_LENGTH = 2.0  # [m]
_VIEW_CONE_LENGTH = 1.2  # [m] how far the drawn view cone reaches
_ESTIMATE_COLOR = (150, 150, 150)  # the estimate the controller sees, drawn faint beside the data
_ARROW_COLOR = (255, 140, 0)
_ARROW_SECONDS = 0.5  # [s] the velocity arrow is the way the estimate moves in this time


class HumanView:
    """The person: its parts as two batched meshes (a sphere at each end, a cylinder between),
    a face whose eyes are at the head gizmo's origin facing its +x, the gaze ray, and the two
    gizmos. The parts are placed by :meth:`show`.

    Args:
        server: Server to draw on.
        gizmos: The scene's drags.
        on_moved: Called with (position [m], wxyz) while the user drags the person's gizmo
            (see :meth:`show`).
        on_gaze_turned: Called with the unit gaze direction while the user turns the head's gizmo.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        gizmos: Gizmos,
        on_moved: Callable[[np.ndarray, np.ndarray], None],
        on_gaze_turned: Callable[[np.ndarray], None],
    ) -> None:
        self._server = server
        self._gizmos = gizmos
        scene = server.scene
        count = len(_PART_NAMES)
        sphere = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        cylinder = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=24)
        hidden = dict(batched_scales=np.zeros(2 * count), batched_colors=_SKIN_COLOR, lod="off", visible=True)
        self.spheres = scene.add_batched_meshes_simple(
            "/person_body/joints",
            sphere.vertices,
            sphere.faces,
            np.tile(IDENTITY, (2 * count, 1)),
            np.zeros((2 * count, 3)),
            **hidden,
        )
        hidden["batched_scales"] = np.zeros((count, 3))
        self.limbs = scene.add_batched_meshes_simple(
            "/person_body/limbs",
            cylinder.vertices,
            cylinder.faces,
            np.tile(IDENTITY, (count, 1)),
            np.zeros((count, 3)),
            **hidden,
        )
        # The person's gizmo slides on the floor's plane and turns about the vertical only.
        self.gizmo = scene.add_transform_controls(
            "/person", scale=0.45, active_axes=(True, True, False), depth_test=False, visible=False
        )
        gizmos.on_drag(self.gizmo, on_moved)
        # The head's gizmo only turns: the gaze.
        self.head = scene.add_transform_controls(
            "/human", scale=0.25, disable_axes=True, disable_sliders=True, depth_test=False, visible=False
        )
        gizmos.on_drag(self.head, lambda _, wxyz: on_gaze_turned(vtf.SO3(wxyz) @ X_AXIS))
        self.face = scene.add_frame(f"{self.head.name}/face", show_axes=False)
        for side in (-1.0, 1.0):
            scene.add_icosphere(
                f"{self.face.name}/eye_{'left' if side > 0 else 'right'}",
                radius=0.022,
                color=(30, 30, 30),
                position=(-0.006, 0.04 * side, 0.01),
            )
        nose = trimesh.creation.cone(radius=0.024, height=0.06)
        scene.add_mesh_simple(
            f"{self.face.name}/nose",
            nose.vertices,
            nose.faces,
            color=_SKIN_COLOR,
            wxyz=vtf.SO3.from_y_radians(np.pi / 2).wxyz,
            position=(-0.012, 0.0, -0.035),
        )
        scene.add_line_segments(
            f"{self.head.name}/gaze_ray",
            np.array([[[0.0, 0.0, 0.0], [_GAZE_RAY_LENGTH, 0.0, 0.0]]]),
            _GAZE_COLOR,
            thickness=LINE_THICKNESS,
        )
        self._drawn: tuple = ()
        self.cone: viser.MeshHandle | None = None
        self._cone_angle: float | None = None
        self.estimate = add_lines(server, "/person_estimate/body", _ESTIMATE_COLOR)
        self.arrow = add_lines(server, "/person_estimate/velocity", _ARROW_COLOR)
        self._estimate_drawn: tuple = ()

    def show(
        self,
        frame: tuple[np.ndarray, np.ndarray],
        eye: np.ndarray,
        gaze: np.ndarray,
        parts: Capsules,
        stale: bool = False,
    ) -> None:
        """Shows the person: its body's parts, a face on the head looking along ``gaze``, the
        gaze ray, and the two gizmos (the person's at ``frame``, the head's at ``eye``).

        Only what changed is sent: a still person costs nothing, a moving one only moves.

        Args:
            frame: The person gizmo's pose: position [m] and a wxyz about the vertical
                (:func:`app.person_pose.frame`); dragging it moves and turns the whole person.
            eye: Point between the eyes [m]; the head's gizmo, which turns the gaze, sits there.
            gaze: Gaze direction (any length > 0).
            parts: The parts the robot keeps clear of (``Human.figure().capsules()``), each a
                capsule between its ends (the head a sphere).
            stale: The person's data timed out: the body is drawn as the keep-out volume.

        Raises:
            ValueError: If ``gaze`` is zero or a part is unknown.
        """
        gaze = np.asarray(gaze, dtype=float)
        norm = np.linalg.norm(gaze)
        if norm < 1e-9:
            raise ValueError("gaze direction is zero")
        u = gaze / norm
        drawn = (np.round(frame[0], 6).tobytes(), np.round(frame[1], 6).tobytes(), np.round(eye, 6).tobytes())
        drawn += (np.round(u, 6).tobytes(), np.round(parts.ends, 6).tobytes(), parts.radius.tobytes(), stale)
        if drawn == self._drawn:
            return
        unknown = set(parts.names) - set(_PART_NAMES)
        if unknown:
            raise ValueError(f"unknown parts {sorted(unknown)}")
        ends = np.zeros((len(_PART_NAMES), 2, 3))
        radius = np.zeros(len(_PART_NAMES))
        for name, part_ends, r in zip(parts.names, parts.ends, parts.radius, strict=True):
            ends[_PART_NAMES.index(name)], radius[_PART_NAMES.index(name)] = part_ends, r
        axis = ends[:, 1] - ends[:, 0]
        length = np.linalg.norm(axis, axis=1)
        direction = np.where(length[:, None] > 1e-9, axis / np.maximum(length, 1e-9)[:, None], Z_AXIS)
        colors = np.tile(np.array(_KEEP_OUT_COLOR, np.uint8), (len(_PART_NAMES), 1)) if stale else _PART_COLORS
        with self._server.atomic():
            self.spheres.batched_positions = ends.reshape(-1, 3)
            self.spheres.batched_scales = np.repeat(radius, 2)
            self.limbs.batched_positions = ends.mean(axis=1)
            self.limbs.batched_wxyzs = np.array([rotation_from_z(d) for d in direction])
            self.limbs.batched_scales = np.column_stack([radius, radius, np.where(radius > 0, length, 0.0)])
            self.spheres.batched_colors = np.repeat(colors, 2, axis=0)
            self.limbs.batched_colors = colors
            if "head" in parts.names:
                center, r = ends[_PART_NAMES.index("head"), 0], radius[_PART_NAMES.index("head")]
                self.face.position = (_surface_along(eye, u, center, r), 0.0, 0.0)
            if not self._gizmos.held(self.gizmo):
                move(self.gizmo, frame[0], frame[1])
            if not self._gizmos.held(self.head):
                move(self.head, eye, _facing(u), X_AXIS)
            self.gizmo.visible = self.head.visible = True
        self._drawn = drawn

    def show_estimate(self, parts: Capsules | None, arrow: tuple[np.ndarray, np.ndarray] | None) -> None:
        """Shows the person's estimate (what the controller sees) faint: every part as the line
        between its ends, and its velocity as an arrow from ``arrow``'s point [m] along its
        velocity [m/s] (the way it moves in :data:`_ARROW_SECONDS`); None hides them."""
        drawn = () if parts is None else (np.round(parts.ends, 4).tobytes(),)
        drawn += () if arrow is None else (np.round(np.concatenate(arrow), 4).tobytes(),)
        if drawn == self._estimate_drawn:
            return
        self._estimate_drawn = drawn
        with self._server.atomic():
            if parts is None:
                self.estimate.visible = False
            else:
                ends = np.asarray(parts.ends, float)
                ends = ends[np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1) > 1e-6]  # the head: a point
                if len(ends):
                    self.estimate.points = ends
                self.estimate.visible = bool(len(ends))
            if arrow is None or np.linalg.norm(arrow[1]) * _ARROW_SECONDS < 0.01:
                self.arrow.visible = False
            else:
                start, velocity = np.asarray(arrow[0], float), np.asarray(arrow[1], float)
                tip = start + _ARROW_SECONDS * velocity
                back = -0.25 * (tip - start)  # two barbs, a quarter of the shaft, about the vertical
                side = np.cross(back, Z_AXIS)
                side = side if np.linalg.norm(side) > 1e-9 else np.cross(back, X_AXIS)
                side *= 0.5 * np.linalg.norm(back) / np.linalg.norm(side)
                self.arrow.points = np.array([[start, tip], [tip, tip + back + side], [tip, tip + back - side]])
                self.arrow.visible = True

    def show_view_cone(self, half_angle: float | None) -> None:
        """Shows the person's view cone around the gaze ray, of ``half_angle`` [degrees], or hides it (None)."""
        if half_angle is not None and half_angle != self._cone_angle:
            radius = _VIEW_CONE_LENGTH * np.tan(np.radians(half_angle))
            ring = np.linspace(0.0, 2 * np.pi, 33)[:-1]
            base = np.column_stack([np.full(32, _VIEW_CONE_LENGTH), radius * np.cos(ring), radius * np.sin(ring)])
            vertices = np.vstack([np.zeros(3), base])
            faces = np.array([(0, 1 + i, 1 + (i + 1) % 32) for i in range(32)])
            self.cone = self._server.scene.add_mesh_simple(
                f"{self.head.name}/view_cone", vertices, faces, color=_GAZE_COLOR, opacity=0.18, side="double"
            )
            self._cone_angle = half_angle
        if self.cone is not None:
            self.cone.visible = half_angle is not None


def _surface_along(eye: np.ndarray, u: np.ndarray, center: np.ndarray, radius: float) -> float:
    """How far along the unit ``u`` from ``eye`` the sphere (``center``, ``radius``) ends [m]; 0
    when the eye is outside it. The face sits there, on the head, where the gaze leaves it."""
    w = np.asarray(eye, float) - np.asarray(center, float)
    b, c = float(w @ u), float(w @ w) - radius**2
    return 0.0 if c >= 0 else -b + float(np.sqrt(b * b - c))


def _facing(direction: np.ndarray) -> np.ndarray:
    """Returns the wxyz of a frame with +x along a unit ``direction`` and +z as upward as possible."""
    up = Z_AXIS if abs(direction[2]) < 0.99 else X_AXIS
    y = np.cross(up, direction)
    y /= np.linalg.norm(y)
    return vtf.SO3.from_matrix(np.column_stack([direction, y, np.cross(direction, y)])).wxyz
