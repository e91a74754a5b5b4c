"""The HTTP and WebSocket API on the live session (docs/api.md).

:func:`create_api` (application.py) builds it: the security checks (security.py) and request
limits (limits.py) in front, the error answers (errors.py), and one router per domain
(routes/), each route acting on the application's :class:`~app.api.context.ApiContext`.
"""

from app.api.application import create_api
from app.api.offline_runs import MAX_RUN_PERIODS

__all__ = ["MAX_RUN_PERIODS", "create_api"]
