"""``python -m app``: the live tuning app (API.md, "Starting it")."""

from __future__ import annotations

import argparse
import ipaddress
import os
import sys

import uvicorn

from app.api import create_api
from app.loop import ControlLoop
from app.session import Session
from solver import scenario
from solver.errors import CobotError

DEFAULT_SCENARIO = "s4-gaze"


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m app", description=__doc__)
    parser.add_argument("--host", default="127.0.0.1", help="address both servers bind (default: loopback)")
    parser.add_argument("--viser-port", type=int, default=8080, help="the 3D tuning page")
    parser.add_argument("--api-port", type=int, default=8000, help="the HTTP API")
    parser.add_argument("--headless", action="store_true", help="the loop and the API without the 3D page")
    parser.add_argument("--scenario", default=DEFAULT_SCENARIO, help="a shipped scenario's name or a file")
    parser.add_argument("--token", default=os.environ.get("COBOT_TOKEN"), help="bearer token (or COBOT_TOKEN)")
    args = parser.parse_args(argv)
    if not is_loopback(args.host) and not args.token:
        parser.error(f"binding {args.host} needs --token (or COBOT_TOKEN): the API would be open to the network")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    try:
        session = Session(scenario.read(args.scenario))
    except CobotError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    loop = ControlLoop(session)
    view: dict = {}

    def start_view() -> None:
        import viser

        from app.viewer import Viewer

        server = viser.ViserServer(host=args.host, port=args.viser_port, verbose=False)
        if server.get_port() != args.viser_port:
            server.stop()
            raise SystemExit(f"error: port {args.viser_port} is taken (Viser would have moved to {server.get_port()})")
        view["server"], view["viewer"] = server, Viewer(server, session, loop)
        view["viewer"].start()

    def stop_view() -> None:
        if "viewer" in view:
            view["viewer"].stop()
            view["server"].stop()

    viewer_url = None if args.headless else f"http://{args.host}:{args.viser_port}/"
    api = create_api(
        session,
        loop,
        token=args.token,
        on_start=None if args.headless else start_view,
        on_stop=stop_view,
        viewer_url=viewer_url,
    )
    print(
        f"Cobot IK Studio: API http://{args.host}:{args.api_port}/"
        + (f", 3D page {viewer_url}" if viewer_url else " (headless)"),
        flush=True,
    )
    uvicorn.run(api, host=args.host, port=args.api_port, log_level="warning", timeout_graceful_shutdown=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
