"""``python -m app``: the live tuning app, its 3D page and its HTTP API on one live session."""

from __future__ import annotations

import argparse
import ipaddress
import os
import sys
from urllib.parse import quote

import uvicorn

from app.api import MAX_RUN_PERIODS, create_api
from app.api.limits import Limits
from app.loop import GIL_SWITCH_INTERVAL
from app.origin import OriginPolicy
from app.session import LIVE_RATE, TRACKER_NOISE, Session
from app.switching_loop import SPIN_SHARE, SwitchingLoop
from app.token_check import TokenCheck
from app.tuning import Tuner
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
    parser.add_argument(
        "--rate",
        type=float,
        default=None,
        metavar="HZ",
        help=f"the control loop's rate, {LIVE_RATE[0]:g} to {LIVE_RATE[1]:g} Hz (default: the scenario's 1/dt,"
        " 100 Hz for every shipped one)",
    )
    parser.add_argument(
        "--plant",
        choices=scenario.PLANTS,
        default=None,
        help="what the commands drive: the kinematic robot or a simulated arm with mass, servos and"
        " contacts (default: the scenario's plant, kinematic for the s scenarios)",
    )
    parser.add_argument(
        "--tracker-noise",
        type=float,
        default=TRACKER_NOISE,
        metavar="M",
        help="the human tracker's noise per coordinate that the person's estimate assumes [m], 0 to 0.2"
        f" (default {TRACKER_NOISE:g})",
    )
    parser.add_argument(
        "--token",
        default=os.environ.get("COBOT_TOKEN"),
        help="required by every port the app opens: the API (Authorization: Bearer TOKEN) and the 3D page"
        " (open the link printed at start-up once; it sets a cookie) (or COBOT_TOKEN)",
    )
    parser.add_argument(
        "--loop-spin",
        type=float,
        default=None,
        metavar="US",
        help="the compiled loop spins this long before each deadline instead of sleeping, 0 to below the period"
        f" (default {SPIN_SHARE * 100:.0f}%% of the period)",
    )
    defaults = Limits()
    parser.add_argument(
        "--rate-limit",
        type=float,
        default=defaults.rate,
        metavar="PER_S",
        help=f"write requests per second per client address, 0 = no limit (default {defaults.rate:g})",
    )
    parser.add_argument(
        "--rate-burst",
        type=int,
        default=defaults.burst,
        metavar="N",
        help=f"write requests a client may send at once (default {defaults.burst})",
    )
    parser.add_argument(
        "--max-body",
        type=int,
        default=defaults.max_body_bytes,
        metavar="BYTES",
        help=f"largest request body; larger gets 413 (default {defaults.max_body_bytes})",
    )
    parser.add_argument(
        "--allow-origin",
        action="append",
        default=[],
        metavar="HOST",
        help="a further host whose pages may use the API and stream (loopback and --host always may)",
    )
    parser.add_argument(
        "--max-run-periods",
        type=int,
        default=MAX_RUN_PERIODS,
        metavar="N",
        help=f"longest offline run POST /api/run takes (default {MAX_RUN_PERIODS})",
    )
    args = parser.parse_args(argv)
    try:
        args.limits = Limits(args.max_body, args.rate_limit, args.rate_burst)
    except ValueError as error:
        parser.error(str(error))
    low, high = LIVE_RATE
    if args.rate is not None and not low <= args.rate <= high:
        parser.error(f"--rate must be within {low:g} to {high:g} Hz, got {args.rate:g}")
    if args.loop_spin is not None and not 0 <= args.loop_spin < 1e6 / (args.rate or high):
        parser.error(f"--loop-spin must be at least 0 and below the period, got {args.loop_spin:g}")
    if not 0 <= args.tracker_noise <= 0.2:
        parser.error(f"--tracker-noise must be within 0 to 0.2 m, got {args.tracker_noise:g}")
    if args.max_run_periods < 1:
        parser.error(f"--max-run-periods must be at least 1, got {args.max_run_periods}")
    if not is_loopback(args.host) and not args.token:
        parser.error(f"binding {args.host} needs --token (or COBOT_TOKEN): the API would be open to the network")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    try:
        session = Session(
            scenario.read(args.scenario), rate=args.rate, tracker_noise=args.tracker_noise, plant=args.plant
        )
    except CobotError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    # The Python loop (a session the compiled one does not cover) shares the GIL with the servers'
    # threads: it gets the GIL back within 1 ms of asking rather than Python's default 5 ms.
    sys.setswitchinterval(GIL_SWITCH_INTERVAL)
    loop = SwitchingLoop(session, spin=None if args.loop_spin is None else args.loop_spin * 1e-6)
    tuner = Tuner(session)
    origins = OriginPolicy(args.host, args.allow_origin)
    view: dict = {}

    def start_view() -> None:
        from app.view import Viewer
        from app.viser_guard import start_viser

        server = start_viser(args.host, args.viser_port, TokenCheck(args.token), origins)
        if server.get_port() != args.viser_port:
            server.stop()
            raise SystemExit(f"error: port {args.viser_port} is taken (Viser would have moved to {server.get_port()})")
        view["server"], view["viewer"] = server, Viewer(server, session, loop, tuner)
        view["viewer"].start()

    def stop_view() -> None:
        if "viewer" in view:
            view["viewer"].stop()
            view["server"].stop()

    # 0.0.0.0 (all addresses, as in the Dockerfile) is not an address a browser can open
    shown_host = "127.0.0.1" if args.host in ("0.0.0.0", "::") else args.host
    viewer_url = None if args.headless else f"http://{shown_host}:{args.viser_port}/"
    api = create_api(
        session,
        loop,
        token=args.token,
        on_start=None if args.headless else start_view,
        on_stop=stop_view,
        viewer_url=viewer_url,
        limits=args.limits,
        origins=origins,
        max_run_periods=args.max_run_periods,
        tuner=tuner,
    )
    login = f"?token={quote(args.token, safe='')}" if args.token else ""
    print(
        f"Cobot IK Studio: API http://{shown_host}:{args.api_port}/{login}"
        + (f", 3D page {viewer_url}{login}" if viewer_url else " (headless)"),
        flush=True,
    )
    if args.token:
        print("  (a link sets a cookie and leaves the address; scripts send Authorization: Bearer)", flush=True)
    uvicorn.run(
        api,
        host=args.host,
        port=args.api_port,
        log_level="warning",
        timeout_graceful_shutdown=1,
        ws_max_size=args.limits.max_body_bytes,  # the stream takes no messages; none may be large either
        ws_per_message_deflate=False,  # ~2 KB of state 30 times a second: compressing it costs more than it saves
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
