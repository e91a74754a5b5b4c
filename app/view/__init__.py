"""The 3D tuning page (Viser) on the live session.

:class:`Viewer` redraws it from the session on its own thread: the scene (scene.py: the robot,
obstacles, the person and the overlays, each drawn by its own module, their gizmos' drags in
gizmos.py), the side panel built from the terms' parameters (panels.py) with its Tune folder
(tune_panel.py), and the live plots (plots.py).
"""

from app.view.viewer import Viewer

__all__ = ["Viewer"]
