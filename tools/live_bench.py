"""``python -m tools.live_bench``: the live loop's period jitter under load.

For each rate, a headless app (``python -m app --headless --rate HZ``) runs for ``--seconds``
under the load test's load (tools/load.py: 20 stream clients, the tracker, obstacle and slider
writers, the state and history readers, on threads niced 10); then its ``GET /api/health?window=``
gives the period jitter |period − dt| (p50, p99, max) over the whole run, the missed periods
and the rate over the loop's own clock. Before each, the machine's floor: the same compiled loop
thread with no session to step (each period returns at once) and no load, for as long. Prints
one table row per measurement.
"""

from __future__ import annotations

import argparse
import contextlib
import socket
import subprocess
import sys
import time

import httpx
import numpy as np

from app.loop import jitter_stats
from app.switching_loop import SPIN_SHARE
from solver import compiled, scenario
from tools.load import Load

MAX_WINDOW = 60.0  # [s] the longest window /api/health takes


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_app(rate: float, extra: list[str]) -> tuple[subprocess.Popen, str]:
    port = free_port()
    command = [sys.executable, "-m", "app", "--headless", "--api-port", str(port), "--rate", f"{rate:g}", *extra]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(f"{url}/api/health", timeout=1).status_code == 200:
                return process, url
        time.sleep(0.2)
    process.kill()
    raise SystemExit(f"the app at {rate:g} Hz did not start")


def measure(rate: float, seconds: float, sway: float, extra: list[str]) -> dict:
    process, url = start_app(rate, extra)
    try:
        load = Load(url, tracker_sway=sway, niceness=10)
        load.prepare()
        time.sleep(1.0)
        loops: set[str] = set()
        with httpx.Client(base_url=url, timeout=10) as client:
            load.start()
            first = client.get("/api/health").json()
            started = time.monotonic()
            while time.monotonic() - started < seconds:
                time.sleep(min(2.0, seconds - (time.monotonic() - started)))
                loops.add(client.get("/api/health").json()["loop"])
            last = client.get("/api/health", params={"window": min(seconds, MAX_WINDOW)}).json()
            load.stop()
        return {
            "rate": rate,
            "loops": "+".join(sorted(loops | {last["loop"]})),
            "held_hz": (last["periods"] - first["periods"]) / (last["uptime_s"] - first["uptime_s"]),
            "p50": last["jitter_p50_ms"],
            "p99": last["jitter_p99_ms"],
            "max": last["jitter_max_ms"],
            "missed": last["missed_periods"] - first["missed_periods"],
            "scheduling": last["scheduling"],
            "requests": sum(load.statuses.values()),
            "errors": len(load.errors) + sum(n for (_, code), n in load.statuses.items() if code >= 400),
        }
    finally:
        process.kill()
        process.wait()


def floor(rate: float, seconds: float) -> dict:
    """An empty compiled loop at ``rate`` for ``seconds``: what the machine gives any thread."""
    live = compiled.live_loop(scenario.read("s4-gaze").robot, 1.0 / rate, SPIN_SHARE / rate)
    live.start()
    time.sleep(seconds)
    starts, periods, missed, *_ = live.timings(int(seconds * rate))
    live.stop()
    stats = jitter_stats(starts, 1.0 / rate, time.monotonic())
    return {
        "rate": rate,
        "loops": "empty compiled loop, no load",
        "held_hz": (len(starts) - 1) / float(np.ptp(starts)),
        "p50": stats["jitter_p50_ms"],
        "p99": stats["jitter_p99_ms"],
        "max": stats["jitter_max_ms"],
        "missed": missed,
        "scheduling": live.scheduling,
        "requests": 0,
        "errors": 0,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.live_bench", description=__doc__)
    parser.add_argument("--rates", type=float, nargs="+", default=[100.0, 1000.0], metavar="HZ")
    parser.add_argument("--seconds", type=float, default=60.0, help="how long each rate runs under load")
    parser.add_argument(
        "--tracker-sway",
        type=float,
        default=0.05,
        metavar="M",
        help="how far the tracker moves the person's eyes (the load test's 0.05 m; 0: the person stands still)",
    )
    parser.add_argument("app_args", nargs="*", help="further arguments for python -m app (after --)")
    args = parser.parse_args(argv)
    print("| rate | loop | held [Hz] | jitter p50 [ms] | p99 [ms] | max [ms] | missed | scheduling | requests |")
    print("|---:|---|---:|---:|---:|---:|---:|---|---:|")
    for rate in args.rates:
        for r in (floor(rate, args.seconds), measure(rate, args.seconds, args.tracker_sway, args.app_args)):
            print(
                f"| {r['rate']:g} Hz | {r['loops']} | {r['held_hz']:.1f} | {r['p50']:.3f} | {r['p99']:.3f} | "
                f"{r['max']:.3f} | {r['missed']} | {r['scheduling']} | {r['requests']} ({r['errors']} failed) |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
