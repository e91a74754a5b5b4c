"""The scene's gizmos: their drags reported in order on one thread, and how nodes are placed.

The ``show`` methods of the scene's parts may be called from any thread (the viewer pushes the
scene at ~30 Hz from its own). They never fire the drag callbacks, which run in order on one
thread owned by :class:`Gizmos`, and while the user drags a gizmo they leave it where the user
holds it (:meth:`Gizmos.held`).
"""

from __future__ import annotations

import concurrent.futures
import logging
from collections.abc import Callable

import numpy as np
import viser
import viser.transforms as vtf

_LOG = logging.getLogger(__name__)

X_AXIS = np.array([1.0, 0.0, 0.0])
Z_AXIS = np.array([0.0, 0.0, 1.0])
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


class Gizmos:
    """The drags of a scene's gizmos."""

    def __init__(self) -> None:
        self.callbacks = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="scene-callbacks")
        self.dragging: set[str] = set()  # Names of gizmos the user is dragging.

    def on_drag(
        self,
        gizmo: viser.TransformControlsHandle,
        callback: Callable[[np.ndarray, np.ndarray], None],
    ) -> None:
        """Reports the user's drags of a gizmo to ``callback(position, wxyz)``."""

        # Async: runs on the server's event loop, so phases arrive in order.
        @gizmo.on_update
        async def _(event: viser.TransformControlsEvent) -> None:
            if event.phase == "start":
                self.dragging.add(gizmo.name)
                return
            if event.phase == "end":
                self.dragging.discard(gizmo.name)
            pose = (gizmo.position.copy(), gizmo.wxyz.copy())
            self.callbacks.submit(callback, *pose).add_done_callback(_log_failure)

    def held(self, gizmo: viser.TransformControlsHandle) -> bool:
        """Whether the user is dragging ``gizmo``: the scene leaves it where the user holds it."""
        return gizmo.name in self.dragging

    def remove(self, gizmo: viser.TransformControlsHandle) -> None:
        """Removes ``gizmo`` from the scene, and from the drags."""
        self.dragging.discard(gizmo.name)
        gizmo.remove()


def move(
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


def rotation_from_z(direction: np.ndarray) -> np.ndarray:
    """Returns the wxyz of the shortest rotation taking +z onto a unit ``direction``."""
    w = 1.0 + direction[2]
    if w < 1e-9:
        return np.array([0.0, 1.0, 0.0, 0.0])
    wxyz = np.array([w, -direction[1], direction[0], 0.0])
    return wxyz / np.linalg.norm(wxyz)


def _log_failure(future: concurrent.futures.Future) -> None:
    """Logs the exception of a drag callback, which would otherwise be lost."""
    if future.exception() is not None:
        _LOG.error("scene drag callback failed", exc_info=future.exception())
