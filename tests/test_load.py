"""Load: 20 websocket clients and concurrent API writers for 30 s against the real app (loopback
only); then a 50 Hz tracker of the person's body for 30 s.

What must hold: the control loop keeps ≥ 95 Hz (sampled from /api/health every 3 s), no
request gets a 5xx (nor a 429: the writers together stay under the default write rate, as
a GUI plus a 100 Hz tracker do), every stream client keeps receiving, and the server's
resident memory stays flat (VmRSS from /proc at the start and the end).
"""

import collections
import os
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from app.person_pose import standing_body
from tests.app_server import AppProcess
from tools.load import STREAM_CLIENTS, WRITERS, Load, paced

pytestmark = pytest.mark.slow

DURATION = float(os.environ.get("COBOT_LOAD_SECONDS", "30"))  # [s]; longer for a soak
MIN_LOOP_HZ = 95.0
MAX_RSS_GROWTH_MB = 30.0
TRACKER_HZ = 50.0  # a body tracker's rate (PUT /api/human with a body)


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS")


@pytest.fixture(scope="module")
def app():
    process = AppProcess("--headless")  # the default scenario (s4-gaze: gaze, relaxation)
    process.wait_ready()
    yield process
    process.stop()


def test_loop_rate_errors_and_memory_under_load(app):
    load = Load(app.url)
    load.prepare()
    with httpx.Client(base_url=app.url, timeout=10) as c:
        c.get("/api/history", params={"seconds": 10})
    time.sleep(1.0)
    # The load generator shares the 2 cores with the server here (in use, trackers and browsers
    # run on other machines): it runs at a lower priority so that it loads the server's threads
    # rather than starving the whole process.
    os.nice(10)
    rss_start = rss_mb(app.process.pid)
    load.start()
    rates, started = [], time.monotonic()
    with httpx.Client(base_url=app.url, timeout=10) as c:
        first = c.get("/api/health").json()
        while (elapsed := time.monotonic() - started) < DURATION:
            time.sleep(min(3.0, DURATION - elapsed))
            health = c.get("/api/health").json()
            rates.append(health["loop_hz"])
    load.stop()
    # the rate held over the whole run, from the loop's own period count and clock
    held = (health["periods"] - first["periods"]) / (health["uptime_s"] - first["uptime_s"])
    rss_end = rss_mb(app.process.pid)
    with httpx.Client(base_url=app.url, timeout=10) as c:
        state = c.get("/api/state").json()
    statuses, errors, received = load.statuses, load.errors, load.received
    writes = sum(n for (name, _), n in statuses.items() if name in WRITERS)
    print(
        f"\nloop rate under load [Hz]: {rates} (min {min(rates):.0f}); RSS {rss_start:.1f} → {rss_end:.1f} MB "
        f"(+{rss_end - rss_start:.1f}); {sum(statuses.values())} requests ({writes / DURATION:.0f} writes/s), "
        f"{sum(received)} stream messages ({sum(received) / STREAM_CLIENTS / DURATION:.1f} Hz per client); "
        f"statuses {dict(statuses)}"
    )
    assert not errors, errors[:5]
    assert all(code < 500 for _, code in statuses), statuses
    assert all(code != 429 for _, code in statuses), statuses  # the GUI and a 100 Hz tracker stay under the limit
    assert all(code in (200, 201) for _, code in statuses), statuses
    assert min(received) > 20 * DURATION, received  # every client kept receiving (~30 Hz)
    assert state["faults"] == 0
    assert rss_end - rss_start < MAX_RSS_GROWTH_MB
    assert held >= MIN_LOOP_HZ, (held, rates)


def test_a_50_hz_tracker_of_bodies_keeps_the_loop_at_its_rate(app):
    """The tracker path: a walking person's body PUT at 50 Hz (with a timeout) for the whole run,
    speed and separation monitoring on, so every period sees the body, its velocity estimate and
    S_p: the loop keeps its rate over its own clock, no request gets a 5xx, the person never goes
    stale, and the controller gets the estimated velocity."""
    stop = threading.Event()
    statuses: collections.Counter = collections.Counter()
    errors: list[str] = []
    eye, gaze = [1.2, -0.9, 0.6], [-1.0, 0.6, -0.6]
    body = standing_body({"eye": eye, "gaze": gaze})
    with httpx.Client(base_url=app.url, timeout=10) as c:
        assert c.patch("/api/params", json={"ssm": {"enabled": True}}).status_code == 200

    def tracker() -> None:
        with httpx.Client(base_url=app.url, timeout=10) as client:
            for k in paced(TRACKER_HZ, stop):
                sway = [0.3 * np.sin(2 * np.pi * k / (4 * TRACKER_HZ)), 0.0, 0.0]  # 0.47 m/s at most
                person = {
                    "eye": np.add(eye, sway).tolist(),
                    "gaze": gaze,
                    "body": {name: np.add(p, sway).tolist() for name, p in body.items()},
                    "timeout": 0.5,
                }
                try:
                    statuses[client.put("/api/human", json=person).status_code] += 1
                except httpx.HTTPError as error:
                    errors.append(repr(error))

    os.nice(10)  # as above: the load generator yields to the server
    thread = threading.Thread(target=tracker)
    thread.start()
    seen: list[dict] = []
    with httpx.Client(base_url=app.url, timeout=10) as c:
        time.sleep(1.0)
        first, started = c.get("/api/health").json(), time.monotonic()
        while time.monotonic() - started < DURATION:
            time.sleep(1.0)
            seen.append(c.get("/api/state").json())
        health = c.get("/api/health").json()
    stop.set()
    thread.join(timeout=15)
    held = (health["periods"] - first["periods"]) / (health["uptime_s"] - first["uptime_s"])
    puts = sum(statuses.values())
    print(f"\nloop rate under a {TRACKER_HZ} Hz body tracker: {held:.1f} Hz; {puts} PUTs; statuses {dict(statuses)}")
    assert not errors, errors[:5]
    assert set(statuses) == {200}, statuses
    assert held >= MIN_LOOP_HZ, held
    assert puts >= 0.8 * TRACKER_HZ * (DURATION + 1.0)  # the tracker kept its pace (niced, on a busy machine)
    assert not any(s["human"]["stale"] for s in seen)
    assert sum(s["human"]["velocity"] is not None for s in seen) >= 0.8 * len(seen)  # measured, not assumed
    assert all(s["metrics"]["separation"] is not None for s in seen)  # monitored every period sampled
    assert seen[-1]["faults"] == 0
