"""What the 3D scene draws over the robot: the reference path and the hand's trail, the distance
segments (gaze, robot–obstacle pairs, the closest robot–person pair with S and S_p), and the
draggable goal."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import viser

from app.view.gizmos import IDENTITY, Gizmos, move

LINE_THICKNESS = 0.012  # [m]
_REFERENCE_COLOR = (30, 100, 255)
_TRAIL_COLOR = (25, 25, 25)
_GAZE_SEGMENT_COLOR = (0, 105, 135)
# Distance colours: red at d_s, through orange and yellow, to green at d_i.
_CLOSENESS_STOPS = np.array([0.0, 0.5, 1.0])
_CLOSENESS_RGB = np.array([[230, 30, 30], [245, 210, 0], [30, 190, 60]], dtype=float)
_NO_SEGMENT = np.zeros((1, 2, 3))


def add_lines(
    server: viser.ViserServer, name: str, colors: tuple[int, int, int] | np.ndarray
) -> viser.LineSegmentsHandle:
    """Adds a hidden line segments node, to be filled by a ``show`` method."""
    return server.scene.add_line_segments(
        name, _NO_SEGMENT, np.asarray(colors), thickness=LINE_THICKNESS, visible=False
    )


class Overlays:
    """The paths, the distance segments and the goal.

    Args:
        server: Server to draw on.
        gizmos: The scene's drags.
        on_goal_moved: Called with (position [m], wxyz) while the user drags the goal gizmo.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        gizmos: Gizmos,
        on_goal_moved: Callable[[np.ndarray, np.ndarray], None] | None = None,
    ) -> None:
        self._server = server
        self._gizmos = gizmos
        self.reference = add_lines(server, "/paths/reference", _REFERENCE_COLOR)
        self.trail = add_lines(server, "/paths/trail", _TRAIL_COLOR)
        self.gaze_segment = add_lines(server, "/segments/gaze", _GAZE_SEGMENT_COLOR)
        self.pairs = add_lines(server, "/segments/pairs", np.zeros((1, 2, 3), np.uint8))
        self.person_pair = add_lines(server, "/segments/person", np.zeros((1, 2, 3), np.uint8))
        self.separation_label = server.scene.add_label(
            "/segments/separation", "", visible=False, anchor="bottom-center", font_screen_scale=0.8
        )
        self.goal = server.scene.add_transform_controls("/goal", scale=0.2, visible=False)
        if on_goal_moved is not None:
            gizmos.on_drag(self.goal, on_goal_moved)

    def show_paths(self, reference: np.ndarray, trail: np.ndarray) -> None:
        """Shows the reference path and the end effector's actual trail.

        Args:
            reference: (N, 3) reference path points [m]; hidden if N < 2.
            trail: (M, 3) trail points [m]; hidden if M < 2.

        Raises:
            ValueError: If an array is not (K, 3).
        """
        with self._server.atomic():
            _show_polyline(self.reference, reference)
            _show_polyline(self.trail, trail)

    def show_segments(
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
                self.gaze_segment.points = np.asarray(gaze_segment, dtype=float)[None]
            self.gaze_segment.visible = gaze_segment is not None
            if pairs:
                self.pairs.points = np.array([(p, o) for p, o, _ in pairs], dtype=float)
                self.pairs.colors = np.repeat(
                    _closeness_colors(np.array([d for *_, d in pairs]), d_s, d_i)[:, None],
                    2,
                    axis=1,
                )
            self.pairs.visible = bool(pairs)
            if person_pair is not None:
                robot, other, separation, protective = person_pair
                self.person_pair.points = np.array([[robot, other]], dtype=float)
                color = _closeness_colors(np.array([separation]), protective, 2.0 * protective)
                self.person_pair.colors = np.repeat(color[:, None], 2, axis=1)
                self.separation_label.position = 0.5 * (np.asarray(robot) + np.asarray(other))
                text = f"S {separation:.2f} m · S_p {protective:.2f} m"
                if self.separation_label.text != text:
                    self.separation_label.text = text
            self.person_pair.visible = self.separation_label.visible = person_pair is not None

    def show_goal(self, position: np.ndarray | None, wxyz: np.ndarray | None) -> None:
        """Shows the draggable goal gizmo, or hides it.

        Args:
            position: Goal position [m], or None to hide the goal.
            wxyz: Goal orientation; None means identity.
        """
        with self._server.atomic():
            if position is not None and not self._gizmos.held(self.goal):
                move(self.goal, position, IDENTITY if wxyz is None else wxyz)
            self.goal.visible = position is not None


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
