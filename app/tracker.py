"""``python -m app.tracker``: a stand-in for a human tracker, streaming a person to a running app.

It plays a recording (a built-in clip such as ``mocap:walk``, or a CSV file: t, then x y z of
every joint in :data:`solver.person.JOINTS`' order) or a person standing still, and sends what a
tracker would: at ``--rate`` Hz, with ``--noise`` on every coordinate, each message describing
the person ``--latency`` seconds ago (its ``t``, Unix time, that much older), some dropped
(``--dropout``). Messages go over ``WS /api/tracker``; when the app has no such websocket, over
``PUT /api/human`` (docs/api.md).

    python -m app.tracker mocap:walk --offset 1.6 -0.9 -0.2 --yaw 180 --noise 0.01 --latency 0.05
    python -m app.tracker still --duration 10
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Iterator
from urllib.parse import urlsplit, urlunsplit

import httpx
import numpy as np
from websockets.exceptions import ConnectionClosed, InvalidStatus, InvalidURI
from websockets.sync.client import connect

from app import person_pose
from solver.errors import ScenarioError
from solver.person import JOINTS
from solver.recording import CLIPS, Recording, load_track

STILL = "still"
DEFAULT_URL = "http://127.0.0.1:8000"
# The still person's eyes [m] and gaze when no --offset says where: beyond the arms' reach.
STILL_EYE = (1.6, -0.9, 0.6)
STILL_GAZE = (-1.0, 0.6, -0.6)
TIMEOUT_PERIODS = 10  # the data sent holds this many periods: the app treats the person as stale after


class Source:
    """The true person over time: ``pose(t)`` → the ``PUT /api/human`` body at ``t`` [s] from
    the start (``eye``, ``gaze``, ``body``), and ``duration`` [s] (inf: a still person)."""

    def __init__(self, what: str, offset: np.ndarray | None, yaw_deg: float):
        self.what = what
        yaw = math.radians(yaw_deg)
        if what == STILL:
            # the eyes above the pelvis as a standing person's (app.person_pose.STANDING)
            eye = (
                np.array(STILL_EYE, float)
                if offset is None
                else offset + np.array([0.0, 0.0, -person_pose.STANDING["pelvis"][2]])
            )
            ahead = np.array([math.cos(yaw), math.sin(yaw), 0.0]) if yaw_deg else np.array(STILL_GAZE, float)
            pose = {"eye": eye.tolist(), "gaze": ahead.tolist()}
            self.still = {**pose, "body": person_pose.standing_body(pose)}
            self.recording = None
            self.duration = math.inf
            return
        track = load_track(what, JOINTS, "recording")
        self.recording = Recording(track, offset=np.zeros(3) if offset is None else offset, yaw=yaw)
        first = self.recording.joints(0.0)
        forward = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        # the eyes a little in front of the recorded head, looking ahead and down at a bench
        self.eye0 = first["head"] + 0.08 * forward if "head" in first else first[next(iter(first))]
        self.gaze0 = forward + np.array([0.0, 0.0, -0.5])
        self.duration = self.recording.duration

    def pose(self, t: float) -> dict:
        if self.recording is None:
            return {key: (dict(value) if isinstance(value, dict) else list(value)) for key, value in self.still.items()}
        t = min(max(t, 0.0), self.duration)
        eye, gaze = self.recording.gaze_pose(t, self.eye0, self.gaze0)
        body = {name: p.tolist() for name, p in self.recording.joints(t).items()}
        return {"eye": eye.tolist(), "gaze": gaze.tolist(), "body": body}


def noisy(pose: dict, noise: float, rng: np.random.Generator) -> dict:
    """The pose with ``noise`` [m] (σ, per coordinate) on the eyes and every joint."""
    if noise <= 0:
        return pose
    out = {**pose, "eye": (np.asarray(pose["eye"]) + rng.normal(0.0, noise, 3)).tolist()}
    out["body"] = {name: (np.asarray(p) + rng.normal(0.0, noise, 3)).tolist() for name, p in pose["body"].items()}
    return out


def messages(source: Source, args: argparse.Namespace) -> Iterator[tuple[float, dict]]:
    """(when to send [s, monotonic], the message) at ``args.rate`` Hz until ``args.duration``
    (else the recording's end; a still person: forever), dropouts left out."""
    rng = np.random.default_rng(args.seed)
    period = 1.0 / args.rate
    duration = args.duration if args.duration is not None else source.duration
    start, unix_start = time.monotonic(), time.time()
    k = 0
    while k * period <= duration:
        elapsed = k * period
        k += 1
        if args.dropout and rng.random() < args.dropout:
            continue
        described = elapsed - args.latency  # the person as the tracker saw them, latency ago
        message = noisy(source.pose(described), args.noise, rng)
        message["t"] = unix_start + described
        message["timeout"] = max(TIMEOUT_PERIODS * period, 0.5)
        yield start + elapsed, message


def _ws_url(url: str, token: str | None) -> str:
    parts = urlsplit(url)
    scheme = {"http": "ws", "https": "wss"}.get(parts.scheme, parts.scheme)
    query = f"token={token}" if token else ""
    return urlunsplit((scheme, parts.netloc, "/api/tracker", query, ""))


def _wait(when: float) -> None:
    delay = when - time.monotonic()
    if delay > 0:
        time.sleep(delay)


def stream(args: argparse.Namespace, source: Source, out=sys.stdout) -> int:
    """Sends the messages; returns the number of errors the app answered."""
    headers = {"Authorization": f"Bearer {args.token}"} if args.token else {}
    errors = sent = 0
    try:
        websocket = connect(_ws_url(args.url, args.token), additional_headers=headers, open_timeout=5)
    except (InvalidStatus, InvalidURI, OSError) as error:
        status = getattr(getattr(error, "response", None), "status_code", None)
        if status in (401, 403):
            raise SystemExit(f"the app refused the tracker websocket ({status}): check --token") from None
        print(f"no websocket ({error}); sending PUT /api/human instead", file=out)
        websocket = None
    if websocket is not None:
        with websocket:
            for when, message in messages(source, args):
                _wait(when)
                try:
                    websocket.send(json.dumps(message))
                except ConnectionClosed:
                    raise SystemExit("the app closed the tracker websocket") from None
                sent += 1
                while True:  # answers come only on error
                    try:
                        answer = websocket.recv(timeout=0)
                    except TimeoutError:
                        break
                    errors += 1
                    print(f"refused: {answer}", file=out)
    else:
        with httpx.Client(base_url=args.url, headers=headers, timeout=5) as client:
            for when, message in messages(source, args):
                _wait(when)
                response = client.put("/api/human", json=message)
                sent += 1
                if response.status_code != 200:
                    errors += 1
                    print(f"refused ({response.status_code}): {response.text}", file=out)
    print(f"sent {sent} updates, {errors} refused", file=out)
    return errors


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m app.tracker",
        description="Stream a recorded or still person to a running app as a human tracker would (WS /api/tracker).",
    )
    p.add_argument(
        "recording",
        nargs="?",
        default="mocap:walk",
        help=f"a built-in clip ({', '.join(CLIPS)}), a CSV file (t, then x y z per joint in the order "
        f"{' '.join(JOINTS)}), or '{STILL}' (a person standing still); default mocap:walk",
    )
    p.add_argument("--url", default=DEFAULT_URL, help=f"the app's API (default {DEFAULT_URL})")
    p.add_argument("--token", default=None, help="the app's token (--token or COBOT_TOKEN of python -m app)")
    p.add_argument("--rate", type=float, default=30.0, help="updates per second [Hz] (default 30)")
    p.add_argument("--noise", type=float, default=0.0, help="σ of the noise per coordinate [m] (default 0)")
    p.add_argument("--latency", type=float, default=0.0, help="each update describes the person this long ago [s]")
    p.add_argument("--dropout", type=float, default=0.0, help="the probability that an update is lost (default 0)")
    p.add_argument("--seed", type=int, default=0, help="of the noise and the dropouts (default 0)")
    p.add_argument(
        "--offset",
        type=float,
        nargs=3,
        metavar=("X", "Y", "Z"),
        default=None,
        help="where the recording's root (the pelvis) is at its first frame [m]; for 'still', the pelvis",
    )
    p.add_argument("--yaw", type=float, default=0.0, help="the heading turned about z [deg] (180: walks along −x)")
    p.add_argument("--duration", type=float, default=None, help="[s] (default: the recording's; 'still': forever)")
    return p


def check(args: argparse.Namespace, p: argparse.ArgumentParser) -> None:
    if not (math.isfinite(args.rate) and 0 < args.rate <= 1000):
        p.error(f"--rate must be in (0, 1000] Hz (got {args.rate})")
    for name in ("noise", "latency"):
        value = getattr(args, name)
        if not (math.isfinite(value) and 0 <= value <= 10):
            p.error(f"--{name} must be in [0, 10] (got {value})")
    if not 0 <= args.dropout < 1:
        p.error(f"--dropout must be a probability in [0, 1) (got {args.dropout})")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration >= 0):
        p.error(f"--duration must be a number of seconds ≥ 0 (got {args.duration})")


def main(argv: list[str] | None = None) -> int:
    p = parser()
    args = p.parse_args(argv)
    check(args, p)
    try:
        source = Source(args.recording, None if args.offset is None else np.array(args.offset, float), args.yaw)
    except ScenarioError as error:
        p.error(str(error))
    try:
        return 1 if stream(args, source) else 0
    except KeyboardInterrupt:
        return 0
    except httpx.HTTPError as error:
        raise SystemExit(f"cannot reach the app at {args.url}: {error}") from None


if __name__ == "__main__":
    sys.exit(main())
