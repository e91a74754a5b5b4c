"""The obstacles in the 3D scene: each translucent, with a gizmo that drags it."""

from __future__ import annotations

import dataclasses
import itertools
import threading
from collections.abc import Callable

import numpy as np
import trimesh
import viser
import viser.transforms as vtf

from app.view.gizmos import IDENTITY, Z_AXIS, Gizmos, move, rotation_from_z

_COLOR = (150, 90, 230)
_OPACITY = 0.5


def capsule_endpoints(center: np.ndarray, wxyz: np.ndarray, length: float) -> tuple[np.ndarray, np.ndarray]:
    """Returns a capsule's segment end points ``a``, ``b`` from its gizmo pose.

    A capsule's gizmo sits at the segment's midpoint, its local +z axis along
    ``b - a``; this inverts that, e.g. after ``on_moved``.

    Args:
        center: Segment midpoint [m].
        wxyz: Gizmo orientation.
        length: Distance between ``a`` and ``b`` [m].
    """
    half = vtf.SO3(np.asarray(wxyz, dtype=float)) @ (Z_AXIS * (0.5 * length))
    return center - half, center + half


@dataclasses.dataclass
class _Obstacle:
    """An obstacle on screen: its gizmo, and the shape key its geometry was built for."""

    gizmo: viser.TransformControlsHandle
    shape: tuple


class ObstaclesView:
    """The scene's obstacles, drawn from the session's list.

    Args:
        server: Server to draw on.
        gizmos: The scene's drags.
        on_moved: Called with (obstacle id, center [m], wxyz) while the user drags an
            obstacle's gizmo.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        gizmos: Gizmos,
        on_moved: Callable[[str, np.ndarray, np.ndarray], None],
    ) -> None:
        self._server = server
        self._gizmos = gizmos
        self._on_moved = on_moved
        self.shown: dict[str, _Obstacle] = {}
        self._names = (f"/obstacles/{i}" for i in itertools.count())
        self._lock = threading.Lock()

    def show(self, obstacles: list[dict]) -> None:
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
            wanted[obstacle["id"]] = _placement(obstacle)
        with self._lock, self._server.atomic():
            for obstacle_id in self.shown.keys() - wanted.keys():
                self._gizmos.remove(self.shown.pop(obstacle_id).gizmo)
            for obstacle_id, (shape, center, wxyz, axis) in wanted.items():
                obstacle = self.shown.get(obstacle_id)
                if obstacle is None:
                    obstacle = self._add(obstacle_id)
                if obstacle.shape != shape:
                    _add_geometry(self._server, obstacle.gizmo, shape)
                    obstacle.shape = shape
                if not self._gizmos.held(obstacle.gizmo):
                    move(obstacle.gizmo, center, wxyz, axis)

    def _add(self, obstacle_id: str) -> _Obstacle:
        """Adds an obstacle's gizmo, without geometry yet."""
        gizmo = self._server.scene.add_transform_controls(next(self._names))
        self._gizmos.on_drag(gizmo, lambda center, wxyz: self._on_moved(obstacle_id, center, wxyz))
        obstacle = _Obstacle(gizmo, shape=())
        self.shown[obstacle_id] = obstacle
        return obstacle


def _placement(obstacle: dict) -> tuple[tuple, np.ndarray, np.ndarray, np.ndarray | None]:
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
        return ("sphere", float(obstacle["radius"])), np.asarray(obstacle["center"], float), IDENTITY, None
    if shape == "box":
        wxyz = np.asarray(obstacle.get("orientation", (1.0, 0.0, 0.0, 0.0)), float)
        size = tuple(float(s) for s in obstacle["size"])
        return ("box", *size), np.asarray(obstacle["center"], float), wxyz / np.linalg.norm(wxyz), None
    if shape == "capsule":
        a = np.asarray(obstacle["a"], float)
        b = np.asarray(obstacle["b"], float)
        length = float(np.linalg.norm(b - a))
        direction = (b - a) / length if length > 1e-9 else Z_AXIS
        key = ("capsule", float(obstacle["radius"]), length)
        return key, 0.5 * (a + b), rotation_from_z(direction), Z_AXIS
    raise ValueError(f"obstacle {obstacle['id']!r} has unknown shape {shape!r}")


def _add_geometry(server: viser.ViserServer, gizmo: viser.TransformControlsHandle, shape: tuple) -> None:
    """(Re)places the translucent geometry under an obstacle's gizmo and sizes the gizmo."""
    name = f"{gizmo.name}/geometry"
    style = dict(color=_COLOR, opacity=_OPACITY)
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
