"""Viser 3D scene of the tuning app: robot, obstacles, the person, paths and distances.

Rendering only: no controller logic and no GUI panels. Every position is in the
robot's world frame, the URDF root link (Baxter's ``base``), and every
orientation is a unit quaternion ``wxyz`` rotating local into world axes.

The ``set_*`` methods may be called from any thread (the app pushes the robot
at ~30 Hz from a background thread). They never fire the drag callbacks, which
run in order on one thread owned by the scene, and while the user drags a
gizmo the ``set_*`` methods leave that gizmo where the user holds it.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import itertools
import logging
import pathlib
import threading
from collections.abc import Callable

import numpy as np
import trimesh
import viser
import viser.transforms as vtf
import yourdfpy

from app.robot_assets import load_urdf
from solver.person import PARTS, Capsules

_LOG = logging.getLogger(__name__)

_ROBOT_ROOT = "/robot"
_OBSTACLE_COLOR = (150, 90, 230)
_OBSTACLE_OPACITY = 0.5
_SKIN_COLOR = (214, 140, 100)
_SHIRT_COLOR = (60, 105, 170)
_KEEP_OUT_COLOR = (225, 70, 55)  # a stale person: the keep-out volume the robot avoids
_PART_NAMES = tuple(part[0] for part in PARTS)
# The person's colours, part by part: skin where a coworker in short sleeves shows it.
_PART_COLORS = np.array(
    [_SKIN_COLOR if name.startswith(("head", "neck", "forearm")) else _SHIRT_COLOR for name in _PART_NAMES], np.uint8
)
_REFERENCE_COLOR = (30, 100, 255)
_TRAIL_COLOR = (25, 25, 25)
_GAZE_COLOR = (0, 170, 200)
_GAZE_SEGMENT_COLOR = (0, 105, 135)
_GAZE_RAY_LENGTH = 2.0  # [m]
_VIEW_CONE_LENGTH = 1.2  # [m] how far the drawn view cone reaches
_LINE_THICKNESS = 0.012  # [m]
# Distance colours: red at d_s, through orange and yellow, to green at d_i.
_CLOSENESS_STOPS = np.array([0.0, 0.5, 1.0])
_CLOSENESS_RGB = np.array([[230, 30, 30], [245, 210, 0], [30, 190, 60]], dtype=float)
_X_AXIS = np.array([1.0, 0.0, 0.0])
_Z_AXIS = np.array([0.0, 0.0, 1.0])
_IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
_NO_SEGMENT = np.zeros((1, 2, 3))
_ESTIMATE_COLOR = (150, 150, 150)  # the estimate the controller sees, drawn faint beside the data
_ARROW_COLOR = (255, 140, 0)
_ARROW_SECONDS = 0.5  # [s] the velocity arrow is the way the estimate moves in this time


def capsule_endpoints(center: np.ndarray, wxyz: np.ndarray, length: float) -> tuple[np.ndarray, np.ndarray]:
    """Returns a capsule's segment end points ``a``, ``b`` from its gizmo pose.

    A capsule's gizmo sits at the segment's midpoint, its local +z axis along
    ``b - a``; this inverts that, e.g. after ``on_obstacle_moved``.

    Args:
        center: Segment midpoint [m].
        wxyz: Gizmo orientation.
        length: Distance between ``a`` and ``b`` [m].
    """
    half = vtf.SO3(np.asarray(wxyz, dtype=float)) @ (_Z_AXIS * (0.5 * length))
    return center - half, center + half


@dataclasses.dataclass
class _Obstacle:
    """An obstacle on screen: its gizmo, and the shape key its geometry was built for."""

    gizmo: viser.TransformControlsHandle
    shape: tuple


class Scene:
    """The tuning app's 3D scene on a Viser server."""

    def __init__(
        self,
        server: viser.ViserServer,
        urdf_path: pathlib.Path,
        joint_names: list[str],
        on_obstacle_moved: Callable[[str, np.ndarray, np.ndarray], None],
        on_person_moved: Callable[[np.ndarray, np.ndarray], None],
        on_gaze_turned: Callable[[np.ndarray], None],
        on_goal_moved: Callable[[np.ndarray, np.ndarray], None] | None = None,
    ) -> None:
        """Builds the robot, floor grid, the person, paths, segments and goal nodes.

        Args:
            server: Server to draw on.
            urdf_path: Robot URDF; its root link is the world frame.
            joint_names: Controlled joints, in the order of ``set_robot``'s ``q``.
            on_obstacle_moved: Called with (obstacle id, center [m], wxyz) while
                the user drags an obstacle's gizmo.
            on_person_moved: Called with (position [m], wxyz) while the user
                drags the person's gizmo (see :meth:`set_person`).
            on_gaze_turned: Called with the unit gaze direction while the user
                turns the head's gizmo.
            on_goal_moved: Called with (position [m], wxyz) while the user drags
                the goal gizmo.

        Raises:
            ValueError: If a joint name is not a revolute, continuous or
                prismatic joint of the URDF.
        """
        self._server = server
        self._on_obstacle_moved = on_obstacle_moved
        self._callbacks = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="scene-callbacks")
        self._dragging: set[str] = set()  # Names of gizmos the user is dragging.
        self._obstacles: dict[str, _Obstacle] = {}
        self._obstacle_names = (f"/obstacles/{i}" for i in itertools.count())
        self._obstacles_lock = threading.Lock()

        urdf = load_urdf(urdf_path)
        self._add_robot(urdf, joint_names)
        lower, upper = urdf.scene.bounds
        # The grid is the floor the robot stands on: the lowest point of its
        # meshes (Baxter's pedestal feet, z = -0.92 m), not the world z = 0.
        server.scene.add_grid("/floor", width=6.0, height=6.0, position=(0.0, 0.0, lower[2]))
        # Initial view: from in front of the robot, a little to its left and above
        # the arms, so that the arm, its path and a person standing at its right,
        # facing it, all show side by side, the person's face in profile.
        look_at = lower + (upper - lower) * np.array([0.85, 0.3, 0.62])
        server.initial_camera.look_at = look_at
        server.initial_camera.position = look_at + np.linalg.norm(upper - lower) * np.array([0.58, 0.17, 0.27])

        self._add_person(on_person_moved, on_gaze_turned)

        self._reference = self._add_lines("/paths/reference", _REFERENCE_COLOR)
        self._trail = self._add_lines("/paths/trail", _TRAIL_COLOR)
        self._gaze_segment = self._add_lines("/segments/gaze", _GAZE_SEGMENT_COLOR)
        self._pairs = self._add_lines("/segments/pairs", np.zeros((1, 2, 3), np.uint8))
        self._person_pair = self._add_lines("/segments/person", np.zeros((1, 2, 3), np.uint8))
        self._estimate = self._add_lines("/person_estimate/body", _ESTIMATE_COLOR)
        self._arrow = self._add_lines("/person_estimate/velocity", _ARROW_COLOR)
        self._estimate_drawn: tuple = ()
        self._separation_label = server.scene.add_label(
            "/segments/separation", "", visible=False, anchor="bottom-center", font_screen_scale=0.8
        )

        self._goal = server.scene.add_transform_controls("/goal", scale=0.2, visible=False)
        if on_goal_moved is not None:
            self._on_drag(self._goal, on_goal_moved)

    def set_robot(self, q: np.ndarray) -> None:
        """Shows the robot at a configuration.

        Only the controlled joints' frames are sent; the other joints stay at 0
        (mimic joints do not follow).

        Args:
            q: Positions of the controlled joints, in ``joint_names`` order
                ([rad] for revolute, [m] for prismatic joints).

        Raises:
            ValueError: If ``q`` does not have one value per controlled joint.
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (len(self._joint_frames),):
            raise ValueError(f"q has shape {q.shape}, expected ({len(self._joint_frames)},)")
        half = 0.5 * np.where(self._revolute, q, 0.0)
        motion = np.column_stack([np.cos(half), np.sin(half)[:, None] * self._axes])
        wxyz = _quaternion_product(self._origin_wxyz, motion)
        positions = self._origin_positions + np.where(self._revolute, 0.0, q)[:, None] * self._parent_axes
        # One pose field per joint changes: a revolute joint only turns its child
        # frame, a prismatic one only shifts it.
        with self._server.atomic():
            for frame, revolute, position, orientation in zip(
                self._joint_frames, self._revolute, positions, wxyz, strict=True
            ):
                if revolute:
                    frame.wxyz = orientation
                else:
                    frame.position = position

    def link_pose(self, link: str) -> tuple[np.ndarray, np.ndarray]:
        """Returns a link's world pose as currently shown: position [m] and wxyz.

        Args:
            link: URDF link name.

        Raises:
            ValueError: If the URDF has no such link.
        """
        if link not in self._link_frames and link != self._root_link:
            raise ValueError(f"unknown link {link!r}")
        pose = vtf.SE3.identity()
        while link != self._root_link:
            frame, link = self._link_frames[link]
            pose = vtf.SE3.from_rotation_and_translation(vtf.SO3(frame.wxyz), frame.position) @ pose
        return pose.translation(), pose.rotation().wxyz

    def set_obstacles(self, obstacles: list[dict]) -> None:
        """Shows exactly these obstacles, each translucent with a gizmo.

        Unchanged obstacles cost nothing, moved ones only move, and the
        geometry is rebuilt only when an obstacle's shape or size changes.
        Gizmo poses: a sphere's sits unrotated at its center (rotation
        disabled), a box's at its center with its orientation, a capsule's at
        the midpoint of ``a``-``b`` with local +z along ``b - a`` (see
        :func:`capsule_endpoints`).

        Args:
            obstacles: Scenario obstacles, each a dict with an ``"id"`` and a
                ``"shape"``: ``"sphere"`` with ``"center"`` [m] and
                ``"radius"`` [m]; ``"box"`` with ``"center"`` [m], ``"size"``
                (full edge lengths [m]) and optional ``"orientation"`` (wxyz);
                or ``"capsule"`` with end points ``"a"``, ``"b"`` [m] and
                ``"radius"`` [m].

        Raises:
            ValueError: On an unknown shape or a duplicate id.
        """
        wanted = {}
        for obstacle in obstacles:
            if obstacle["id"] in wanted:
                raise ValueError(f"duplicate obstacle id {obstacle['id']!r}")
            wanted[obstacle["id"]] = _obstacle_placement(obstacle)
        with self._obstacles_lock, self._server.atomic():
            for obstacle_id in self._obstacles.keys() - wanted.keys():
                gizmo = self._obstacles.pop(obstacle_id).gizmo
                self._dragging.discard(gizmo.name)
                gizmo.remove()
            for obstacle_id, (shape, center, wxyz, axis) in wanted.items():
                obstacle = self._obstacles.get(obstacle_id)
                if obstacle is None:
                    obstacle = self._add_obstacle(obstacle_id)
                if obstacle.shape != shape:
                    _add_obstacle_geometry(self._server, obstacle.gizmo, shape)
                    obstacle.shape = shape
                if obstacle.gizmo.name not in self._dragging:
                    _move(obstacle.gizmo, center, wxyz, axis)

    def set_person(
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
                (:func:`app.person.frame`); dragging it moves and turns the whole person.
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
        if drawn == self._person_drawn:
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
        direction = np.where(length[:, None] > 1e-9, axis / np.maximum(length, 1e-9)[:, None], _Z_AXIS)
        colors = np.tile(np.array(_KEEP_OUT_COLOR, np.uint8), (len(_PART_NAMES), 1)) if stale else _PART_COLORS
        with self._server.atomic():
            self._joints.batched_positions = ends.reshape(-1, 3)
            self._joints.batched_scales = np.repeat(radius, 2)
            self._limbs.batched_positions = ends.mean(axis=1)
            self._limbs.batched_wxyzs = np.array([_rotation_from_z(d) for d in direction])
            self._limbs.batched_scales = np.column_stack([radius, radius, np.where(radius > 0, length, 0.0)])
            self._joints.batched_colors = np.repeat(colors, 2, axis=0)
            self._limbs.batched_colors = colors
            if "head" in parts.names:
                center, r = ends[_PART_NAMES.index("head"), 0], radius[_PART_NAMES.index("head")]
                self._face.position = (_surface_along(eye, u, center, r), 0.0, 0.0)
            if self._person.name not in self._dragging:
                _move(self._person, frame[0], frame[1])
            if self._head.name not in self._dragging:
                _move(self._head, eye, _facing(u), _X_AXIS)
            self._person.visible = self._head.visible = True
        self._person_drawn = drawn

    def set_estimate(self, parts: Capsules | None, arrow: tuple[np.ndarray, np.ndarray] | None) -> None:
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
                self._estimate.visible = False
            else:
                ends = np.asarray(parts.ends, float)
                ends = ends[np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1) > 1e-6]  # the head: a point
                if len(ends):
                    self._estimate.points = ends
                self._estimate.visible = bool(len(ends))
            if arrow is None or np.linalg.norm(arrow[1]) * _ARROW_SECONDS < 0.01:
                self._arrow.visible = False
            else:
                start, velocity = np.asarray(arrow[0], float), np.asarray(arrow[1], float)
                tip = start + _ARROW_SECONDS * velocity
                back = -0.25 * (tip - start)  # two barbs, a quarter of the shaft, about the vertical
                side = np.cross(back, _Z_AXIS)
                side = side if np.linalg.norm(side) > 1e-9 else np.cross(back, _X_AXIS)
                side *= 0.5 * np.linalg.norm(back) / np.linalg.norm(side)
                self._arrow.points = np.array([[start, tip], [tip, tip + back + side], [tip, tip + back - side]])
                self._arrow.visible = True

    def set_view_cone(self, half_angle: float | None) -> None:
        """Shows the person's view cone around the gaze ray, of ``half_angle`` [degrees], or hides it (None)."""
        if half_angle is not None and half_angle != self._cone_angle:
            radius = _VIEW_CONE_LENGTH * np.tan(np.radians(half_angle))
            ring = np.linspace(0.0, 2 * np.pi, 33)[:-1]
            base = np.column_stack([np.full(32, _VIEW_CONE_LENGTH), radius * np.cos(ring), radius * np.sin(ring)])
            vertices = np.vstack([np.zeros(3), base])
            faces = np.array([(0, 1 + i, 1 + (i + 1) % 32) for i in range(32)])
            self._cone = self._server.scene.add_mesh_simple(
                f"{self._head.name}/view_cone", vertices, faces, color=_GAZE_COLOR, opacity=0.18, side="double"
            )
            self._cone_angle = half_angle
        if self._cone is not None:
            self._cone.visible = half_angle is not None

    def set_paths(self, reference: np.ndarray, trail: np.ndarray) -> None:
        """Shows the reference path and the end effector's actual trail.

        Args:
            reference: (N, 3) reference path points [m]; hidden if N < 2.
            trail: (M, 3) trail points [m]; hidden if M < 2.

        Raises:
            ValueError: If an array is not (K, 3).
        """
        with self._server.atomic():
            _show_polyline(self._reference, reference)
            _show_polyline(self._trail, trail)

    def set_segments(
        self,
        gaze_segment: tuple[np.ndarray, np.ndarray] | None,
        pairs: list[tuple[np.ndarray, np.ndarray, float]],
        d_s: float,
        d_i: float,
        person_pair: tuple[np.ndarray, np.ndarray, float, float] | None = None,
    ) -> None:
        """Shows the gaze segment, the robot-obstacle distance segments and the
        closest robot-person pair with its separation.

        Args:
            gaze_segment: (end effector point, closest gaze ray point) [m], or
                None to hide it.
            pairs: (robot point [m], obstacle point [m], distance [m]) of each
                active pair. Red at or below ``d_s``, through orange and yellow,
                to green at ``d_i`` and beyond.
            d_s: Safety distance [m].
            d_i: Influence distance [m]; if not above ``d_s``, every pair
                farther than ``d_s`` is green.
            person_pair: (robot point [m], person point [m], separation S [m],
                protective distance S_p [m]) of speed and separation
                monitoring's closest pair, or None to hide it. Red at or below
                S_p, through yellow, to green at 2·S_p and beyond; labelled with S and S_p.
        """
        with self._server.atomic():
            if gaze_segment is not None:
                self._gaze_segment.points = np.asarray(gaze_segment, dtype=float)[None]
            self._gaze_segment.visible = gaze_segment is not None
            if pairs:
                self._pairs.points = np.array([(p, o) for p, o, _ in pairs], dtype=float)
                self._pairs.colors = np.repeat(
                    _closeness_colors(np.array([d for *_, d in pairs]), d_s, d_i)[:, None],
                    2,
                    axis=1,
                )
            self._pairs.visible = bool(pairs)
            if person_pair is not None:
                robot, other, separation, protective = person_pair
                self._person_pair.points = np.array([[robot, other]], dtype=float)
                color = _closeness_colors(np.array([separation]), protective, 2.0 * protective)
                self._person_pair.colors = np.repeat(color[:, None], 2, axis=1)
                self._separation_label.position = 0.5 * (np.asarray(robot) + np.asarray(other))
                text = f"S {separation:.2f} m · S_p {protective:.2f} m"
                if self._separation_label.text != text:
                    self._separation_label.text = text
            self._person_pair.visible = self._separation_label.visible = person_pair is not None

    def set_goal(self, position: np.ndarray | None, wxyz: np.ndarray | None) -> None:
        """Shows the draggable goal gizmo, or hides it.

        Args:
            position: Goal position [m], or None to hide the goal.
            wxyz: Goal orientation; None means identity.
        """
        with self._server.atomic():
            if position is not None and self._goal.name not in self._dragging:
                _move(self._goal, position, _IDENTITY if wxyz is None else wxyz)
            self._goal.visible = position is not None

    def _add_robot(self, urdf: yourdfpy.URDF, joint_names: list[str]) -> None:
        """Adds a frame per link at the zero configuration, with the link's meshes."""
        joints = [urdf.joint_map.get(name) for name in joint_names]
        for name, joint in zip(joint_names, joints, strict=True):
            if joint is None or joint.type not in ("revolute", "continuous", "prismatic"):
                raise ValueError(f"{name!r} is not a movable joint of the URDF")

        scene = self._server.scene
        self._root_link = urdf.base_link
        node_names = {urdf.base_link: _ROBOT_ROOT}
        self._link_frames: dict[str, tuple[viser.FrameHandle, str]] = {}
        scene.add_frame(_ROBOT_ROOT, show_axes=False)
        child_joints: dict[str, list[yourdfpy.Joint]] = {}
        for joint in urdf.robot.joints:
            child_joints.setdefault(joint.parent, []).append(joint)
        parents = [urdf.base_link]
        while parents:
            parent = parents.pop()
            for joint in child_joints.get(parent, []):
                origin = _origin(joint)
                node_names[joint.child] = f"{node_names[parent]}/{joint.child}"
                frame = scene.add_frame(
                    node_names[joint.child],
                    show_axes=False,
                    wxyz=vtf.SO3.from_matrix(origin[:3, :3]).wxyz,
                    position=origin[:3, 3],
                )
                self._link_frames[joint.child] = (frame, parent)
                parents.append(joint.child)

        graph = urdf.scene.graph
        for node in graph.nodes_geometry:
            link = graph.transforms.parents[node]
            transform, geometry = graph.get(frame_to=node, frame_from=link)
            # Baking the transform in keeps any mesh scale from the URDF.
            mesh = urdf.scene.geometry[geometry].copy()
            mesh.apply_transform(transform)
            scene.add_mesh_trimesh(f"{node_names[link]}/{node}", mesh)

        origins = np.array([_origin(j) for j in joints]).reshape(-1, 4, 4)
        self._joint_frames = [self._link_frames[j.child][0] for j in joints]
        self._revolute = np.array([j.type != "prismatic" for j in joints], dtype=bool)
        self._axes = np.array([j.axis / np.linalg.norm(j.axis) for j in joints]).reshape(-1, 3)
        self._origin_wxyz = np.array([vtf.SO3.from_matrix(o[:3, :3]).wxyz for o in origins]).reshape(-1, 4)
        self._origin_positions = origins[:, :3, 3]
        # Joint axes in the parent link's frame: the direction prismatic joints shift along.
        self._parent_axes = np.einsum("nij,nj->ni", origins[:, :3, :3], self._axes)

    def _add_person(
        self,
        on_person_moved: Callable[[np.ndarray, np.ndarray], None],
        on_gaze_turned: Callable[[np.ndarray], None],
    ) -> None:
        """Adds the person: its parts as two batched meshes (a sphere at each end, a cylinder
        between), a face whose eyes are at the head gizmo's origin facing its +x, the gaze
        ray, and the two gizmos. The parts are placed by :meth:`set_person`."""
        scene = self._server.scene
        count = len(_PART_NAMES)
        sphere = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        cylinder = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=24)
        hidden = dict(batched_scales=np.zeros(2 * count), batched_colors=_SKIN_COLOR, lod="off", visible=True)
        self._joints = scene.add_batched_meshes_simple(
            "/person_body/joints",
            sphere.vertices,
            sphere.faces,
            np.tile(_IDENTITY, (2 * count, 1)),
            np.zeros((2 * count, 3)),
            **hidden,
        )
        hidden["batched_scales"] = np.zeros((count, 3))
        self._limbs = scene.add_batched_meshes_simple(
            "/person_body/limbs",
            cylinder.vertices,
            cylinder.faces,
            np.tile(_IDENTITY, (count, 1)),
            np.zeros((count, 3)),
            **hidden,
        )
        # The person's gizmo slides on the floor's plane and turns about the vertical only.
        self._person = scene.add_transform_controls(
            "/person", scale=0.45, active_axes=(True, True, False), depth_test=False, visible=False
        )
        self._on_drag(self._person, on_person_moved)
        # The head's gizmo only turns: the gaze.
        self._head = scene.add_transform_controls(
            "/human", scale=0.25, disable_axes=True, disable_sliders=True, depth_test=False, visible=False
        )
        self._on_drag(self._head, lambda _, wxyz: on_gaze_turned(vtf.SO3(wxyz) @ _X_AXIS))
        self._face = scene.add_frame(f"{self._head.name}/face", show_axes=False)
        for side in (-1.0, 1.0):
            scene.add_icosphere(
                f"{self._face.name}/eye_{'left' if side > 0 else 'right'}",
                radius=0.022,
                color=(30, 30, 30),
                position=(-0.006, 0.04 * side, 0.01),
            )
        nose = trimesh.creation.cone(radius=0.024, height=0.06)
        scene.add_mesh_simple(
            f"{self._face.name}/nose",
            nose.vertices,
            nose.faces,
            color=_SKIN_COLOR,
            wxyz=vtf.SO3.from_y_radians(np.pi / 2).wxyz,
            position=(-0.012, 0.0, -0.035),
        )
        scene.add_line_segments(
            f"{self._head.name}/gaze_ray",
            np.array([[[0.0, 0.0, 0.0], [_GAZE_RAY_LENGTH, 0.0, 0.0]]]),
            _GAZE_COLOR,
            thickness=_LINE_THICKNESS,
        )
        self._person_drawn: tuple = ()
        self._cone: viser.MeshHandle | None = None
        self._cone_angle: float | None = None

    def _add_lines(self, name: str, colors: tuple[int, int, int] | np.ndarray) -> viser.LineSegmentsHandle:
        """Adds a hidden line segments node, to be filled by the set_* methods."""
        return self._server.scene.add_line_segments(
            name, _NO_SEGMENT, np.asarray(colors), thickness=_LINE_THICKNESS, visible=False
        )

    def _add_obstacle(self, obstacle_id: str) -> _Obstacle:
        """Adds an obstacle's gizmo, without geometry yet."""
        gizmo = self._server.scene.add_transform_controls(next(self._obstacle_names))
        self._on_drag(
            gizmo,
            lambda center, wxyz: self._on_obstacle_moved(obstacle_id, center, wxyz),
        )
        obstacle = _Obstacle(gizmo, shape=())
        self._obstacles[obstacle_id] = obstacle
        return obstacle

    def _on_drag(
        self,
        gizmo: viser.TransformControlsHandle,
        callback: Callable[[np.ndarray, np.ndarray], None],
    ) -> None:
        """Reports the user's drags of a gizmo to ``callback(position, wxyz)``."""

        # Async: runs on the server's event loop, so phases arrive in order.
        @gizmo.on_update
        async def _(event: viser.TransformControlsEvent) -> None:
            if event.phase == "start":
                self._dragging.add(gizmo.name)
                return
            if event.phase == "end":
                self._dragging.discard(gizmo.name)
            pose = (gizmo.position.copy(), gizmo.wxyz.copy())
            self._callbacks.submit(callback, *pose).add_done_callback(_log_failure)


def _obstacle_placement(obstacle: dict) -> tuple[tuple, np.ndarray, np.ndarray, np.ndarray | None]:
    """Returns an obstacle's shape key and its gizmo's pose.

    Returns:
        The shape key (what the geometry depends on), the gizmo position [m],
        its wxyz, and the local axis whose direction alone matters (None when
        the whole orientation does).

    Raises:
        ValueError: On an unknown shape.
    """
    shape = obstacle["shape"]
    if shape == "sphere":
        return ("sphere", float(obstacle["radius"])), np.asarray(obstacle["center"], float), _IDENTITY, None
    if shape == "box":
        wxyz = np.asarray(obstacle.get("orientation", (1.0, 0.0, 0.0, 0.0)), float)
        size = tuple(float(s) for s in obstacle["size"])
        return ("box", *size), np.asarray(obstacle["center"], float), wxyz / np.linalg.norm(wxyz), None
    if shape == "capsule":
        a = np.asarray(obstacle["a"], float)
        b = np.asarray(obstacle["b"], float)
        length = float(np.linalg.norm(b - a))
        direction = (b - a) / length if length > 1e-9 else _Z_AXIS
        key = ("capsule", float(obstacle["radius"]), length)
        return key, 0.5 * (a + b), _rotation_from_z(direction), _Z_AXIS
    raise ValueError(f"obstacle {obstacle['id']!r} has unknown shape {shape!r}")


def _add_obstacle_geometry(server: viser.ViserServer, gizmo: viser.TransformControlsHandle, shape: tuple) -> None:
    """(Re)places the translucent geometry under an obstacle's gizmo and sizes the gizmo."""
    name = f"{gizmo.name}/geometry"
    style = dict(color=_OBSTACLE_COLOR, opacity=_OBSTACLE_OPACITY)
    kind, *dims = shape
    if kind == "sphere":
        server.scene.add_icosphere(name, radius=dims[0], **style)
        extent = dims[0]
    elif kind == "box":
        server.scene.add_box(name, dimensions=tuple(dims), **style)
        extent = 0.5 * max(dims)
    else:
        radius, length = dims
        capsule = trimesh.creation.capsule(height=length, radius=radius)
        server.scene.add_mesh_simple(name, capsule.vertices, capsule.faces, **style)
        extent = radius + 0.5 * length
    gizmo.scale = float(np.clip(extent + 0.1, 0.15, 0.4))
    gizmo.disable_rotations = kind == "sphere"


def _move(
    handle: viser.SceneNodeHandle,
    position: np.ndarray,
    wxyz: np.ndarray,
    axis: np.ndarray | None = None,
) -> None:
    """Moves a node; viser sends nothing for values it already has.

    Args:
        handle: Node to move.
        position: New position [m].
        wxyz: New orientation.
        axis: If given, the orientation is only changed when it turns this
            local axis elsewhere (a rotation about it is kept).
    """
    handle.position = position
    if axis is not None and np.allclose(vtf.SO3(handle.wxyz) @ axis, vtf.SO3(np.asarray(wxyz)) @ axis):
        return
    handle.wxyz = wxyz


def _show_polyline(handle: viser.LineSegmentsHandle, points: np.ndarray) -> None:
    """Shows points as a polyline, or hides the node for fewer than two points."""
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points have shape {points.shape}, expected (K, 3)")
    if len(points) >= 2:
        handle.points = np.stack([points[:-1], points[1:]], axis=1)
    handle.visible = len(points) >= 2


def _closeness_colors(distances: np.ndarray, d_s: float, d_i: float) -> np.ndarray:
    """Returns (N, 3) uint8 colours: red at ``d_s`` [m] to green at ``d_i`` [m]."""
    t = np.clip((distances - d_s) / max(d_i - d_s, 1e-9), 0.0, 1.0)
    rgb = [np.interp(t, _CLOSENESS_STOPS, _CLOSENESS_RGB[:, c]) for c in range(3)]
    return np.stack(rgb, axis=-1).astype(np.uint8)


def _surface_along(eye: np.ndarray, u: np.ndarray, center: np.ndarray, radius: float) -> float:
    """How far along the unit ``u`` from ``eye`` the sphere (``center``, ``radius``) ends [m]; 0
    when the eye is outside it. The face sits there, on the head, where the gaze leaves it."""
    w = np.asarray(eye, float) - np.asarray(center, float)
    b, c = float(w @ u), float(w @ w) - radius**2
    return 0.0 if c >= 0 else -b + float(np.sqrt(b * b - c))


def _facing(direction: np.ndarray) -> np.ndarray:
    """Returns the wxyz of a frame with +x along a unit ``direction`` and +z as upward as possible."""
    up = _Z_AXIS if abs(direction[2]) < 0.99 else _X_AXIS
    y = np.cross(up, direction)
    y /= np.linalg.norm(y)
    return vtf.SO3.from_matrix(np.column_stack([direction, y, np.cross(direction, y)])).wxyz


def _rotation_from_z(direction: np.ndarray) -> np.ndarray:
    """Returns the wxyz of the shortest rotation taking +z onto a unit ``direction``."""
    w = 1.0 + direction[2]
    if w < 1e-9:
        return np.array([0.0, 1.0, 0.0, 0.0])
    wxyz = np.array([w, -direction[1], direction[0], 0.0])
    return wxyz / np.linalg.norm(wxyz)


def _quaternion_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Returns the row-wise Hamilton products of (N, 4) wxyz arrays."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.column_stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def _origin(joint: yourdfpy.Joint) -> np.ndarray:
    """Returns a joint's 4x4 parent-to-child transform at zero, [m] translation."""
    return np.eye(4) if joint.origin is None else joint.origin


def _log_failure(future: concurrent.futures.Future) -> None:
    """Logs the exception of a drag callback, which would otherwise be lost."""
    if future.exception() is not None:
        _LOG.error("scene drag callback failed", exc_info=future.exception())
