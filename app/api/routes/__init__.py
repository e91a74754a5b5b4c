"""The API's routes, one ``APIRouter`` per domain: the session (state, parameters, control,
history), obstacles, the person (and its tracker's websocket), scenarios (loaded or run
offline), studies, the state stream, and the landing page."""

from app.api.routes import human, landing, obstacles, scenarios, session, stream, tune

ROUTERS = (session.router, obstacles.router, human.router, scenarios.router, tune.router, stream.router, landing.router)
