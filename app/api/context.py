"""What the API's routes act on: one :class:`ApiContext` per application, given to each route."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends
from starlette.requests import HTTPConnection

from app.api.limits import Limits
from app.api.offline_runs import OfflineRuns
from app.api.state_feed import StateFeed
from app.loop import ControlLoop
from app.session import Session
from app.switching_loop import SwitchingLoop
from app.tuning import Tuner


@dataclass
class ApiContext:
    """The live objects behind the routes (the application's ``state.context``).

    Attributes:
        session: the live session.
        loop: the control loop (``GET /api/health``).
        tuner: the studies of the live scene, shared with the Tune panel.
        feed: the state stream's one encoding per tick.
        runs: the offline runs' worker.
        limits: the request limits (a tracker message's size).
        viewer_url: the 3D page's address, for the landing page; None when headless.
    """

    session: Session
    loop: ControlLoop | SwitchingLoop
    tuner: Tuner
    feed: StateFeed
    runs: OfflineRuns
    limits: Limits
    viewer_url: str | None


async def _context(connection: HTTPConnection) -> ApiContext:
    return connection.app.state.context


Context = Annotated[ApiContext, Depends(_context)]
