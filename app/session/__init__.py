"""The live session: one robot, its task, the scene and the tuning parameters (docs/api.md).

:class:`Session` holds it under one lock (session.py); each of its concerns is a mixin in a
module of its own: the Python period (stepping.py), the compiled loop's mailbox
(compiled_bridge.py), the metrics, history and trail (metrics.py), the obstacles
(obstacles.py), the person (human.py), a built-in clip played (clip.py), goal mode (goal.py),
and what readers copy out: the state, the viewer's snapshot, the scene as a scenario (views.py).
No UI imports.
"""

from app.session.human import TRACKER_NOISE
from app.session.metrics import SERIES
from app.session.session import LIVE_RATE, LOOP_MODES, Session
from app.session.views import Snapshot

__all__ = ["LIVE_RATE", "LOOP_MODES", "SERIES", "TRACKER_NOISE", "Session", "Snapshot"]
