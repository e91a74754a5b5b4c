"""Schemathesis against the real app's OpenAPI description: no input gives a 5xx or stops the loop.

The app runs in its own process on a free loopback port (tests/app_server.py), so the
control loop measured afterwards is the one every request went through. Generation is
bounded and seeded (``derandomize``), positive and negative cases both; offline runs are
capped at a few periods so that a generated valid scenario costs milliseconds, not minutes.
"""

import json
import time

import httpx
import pytest
import requests
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.errors import Unsatisfiable
from schemathesis import GenerationMode

from tests.app_server import AppProcess
from tests.conftest import loop_rates, shipped

pytestmark = pytest.mark.slow

EXAMPLES = 30  # per operation and per mode; ~13 operations
RUN_PERIODS = 50  # POST /api/run: the longest offline run the fuzzed server takes
COUNTS: dict[str, int] = {}  # requests sent per mode, operation and status, for the report
REJECTED: list[tuple[str, list, str]] = []  # positive (valid) cases answered 4xx other than 404: label, detail, curl


@pytest.fixture(scope="module")
def app():
    process = AppProcess("--headless", "--scenario", "s1-vertical", "--max-run-periods", str(RUN_PERIODS))
    process.wait_ready()
    yield process
    died = process.process.poll()
    if died is not None:  # say why, in the test's output
        print(f"the server exited with {died}:\n{process.output()[-5000:]}")
    elif not process.responsive():  # say where it hangs
        print(f"the server does not answer; its threads:\n{process.threads()[-20000:]}")
    process.stop()


def refuse(token: str):
    raise ValueError(f"{token} is not JSON")


def operations(app) -> list:
    schema = schemathesis.openapi.from_url(f"{app.url}/openapi.json")
    return [result.ok() for result in schema.get_all_operations()]


def fuzz(operation, mode: GenerationMode, url: str, session: requests.Session):
    """A hypothesis test sending EXAMPLES generated requests to ``operation``."""

    @given(case=operation.as_strategy(generation_mode=mode))
    @settings(
        max_examples=EXAMPLES,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    def call(case):
        response = case.call(base_url=url, session=session, timeout=30)
        label = f"{mode.value} {operation.method.upper()} {operation.path} {response.status_code}"
        COUNTS[label] = COUNTS.get(label, 0) + 1
        assert response.status_code < 500, f"{case.as_curl_command()}: {response.status_code} {response.text}"
        if mode is GenerationMode.POSITIVE and response.status_code >= 300 and response.status_code != 404:
            detail = response.json().get("detail") if response.content else None  # 404: an id that does not exist
            REJECTED.append((label, detail if isinstance(detail, list) else [], case.as_curl_command()))
        if response.headers.get("content-type", [""])[0].startswith("application/json") and response.content:
            json.loads(response.content, parse_constant=refuse)  # strict JSON: no NaN or Infinity tokens

    return call


@pytest.mark.parametrize("mode", [GenerationMode.POSITIVE, GenerationMode.NEGATIVE], ids=["positive", "negative"])
def test_no_input_gives_a_server_error(app, mode):
    """Every operation, EXAMPLES generated requests each (schemathesis's pytest loader is driven by hand:
    its lazy one does not run on pytest 9)."""
    with requests.Session() as session:
        for operation in operations(app):
            try:
                fuzz(operation, mode, app.url, session)()
            except Unsatisfiable:  # nothing to get wrong (GET /api/health has no input): no negative case
                assert mode is GenerationMode.NEGATIVE


# What a request valid per the OpenAPI schema may still be refused for: rules JSON Schema cannot state,
# each named by the start of its message (or its field).
NOT_IN_THE_SCHEMA = {
    "must be below": "a parameter bounded by another one (d_s < d_i, rho_s < rho_i, m_stop < m_slow)",
    "expected a unit quaternion": "a quaternion's norm",
    "expected a non-zero direction": "a zero gaze",
    "exists already": "an id taken by an earlier request (the server's state)",
    "an API run is limited to": "the server's --max-run-periods, over duration / dt",
    "a body part is at most": "a body part's length, between two joints",
}


def unstated_rule(label: str, detail: list) -> str | None:
    """Which rule outside the schema the 422 ``detail`` of a request (``label``) names, or None."""
    for error in detail:
        message, field = error.get("msg", ""), error.get("loc", [])
        for start, rule in NOT_IN_THE_SCHEMA.items():
            if start in message:
                return rule
        if field == ["q0"] and "expected a list of" in message:
            return "q0 has one number per joint of the scenario's robot (another field)"
        if field[:1] and field[0].startswith("q0[") and "is outside its" in message:
            return "q0 within the joint limits of the scenario's robot (another field)"
    return None


def test_valid_requests_are_accepted():
    """Positive cases (valid per /openapi.json) get 2xx, or 404 for an id that does not exist; a 422 only
    for a rule the schema cannot state. Runs after test_no_input_gives_a_server_error, which sends them."""
    positive = sum(n for label, n in COUNTS.items() if label.startswith("positive "))
    assert positive > 100, COUNTS
    unexplained = [(label, detail, curl) for label, detail, curl in REJECTED if unstated_rule(label, detail) is None]
    assert not unexplained, unexplained[:5]


def test_the_largest_radius_the_schema_admits_is_accepted(app):
    radius = app_schema_maximum(app, "Sphere", "radius")
    with httpx.Client(base_url=app.url, timeout=30) as client:
        far = [90.0, 90.0, 90.0]  # a sphere that large nowhere near the arm
        created = client.post("/api/obstacles", json={"shape": "sphere", "center": far, "radius": radius})
        assert created.status_code == 201, created.text
        client.delete(f"/api/obstacles/{created.json()['id']}")
        too_large = client.post("/api/obstacles", json={"shape": "sphere", "center": far, "radius": radius * 1.01})
    assert too_large.status_code == 422, too_large.text


def test_a_scenario_key_is_absent_or_has_a_value_never_null(app):
    """The schema admits no null in a scenario, and the validation refuses it, naming the key."""
    schema = httpx.get(f"{app.url}/openapi.json", timeout=10).json()
    body = schema["paths"]["/api/scenario"]["post"]["requestBody"]["content"]["application/json"]["schema"]
    assert "null" not in json.dumps(body)
    with httpx.Client(base_url=app.url, timeout=30) as client:
        response = client.post("/api/scenario", json={**shipped("s1-vertical"), "description": None})
    assert response.status_code == 422, response.text
    assert "description" in response.text


def app_schema_maximum(app, model: str, field: str) -> float:
    schema = httpx.get(f"{app.url}/openapi.json", timeout=10).json()
    return schema["components"]["schemas"][model]["properties"][field]["maximum"]


IN_BOUNDS = st.one_of(st.floats(-2.0, 2.0), st.sampled_from([0.0, -0.0, 5e-324, 100.0, -100.0]))  # scenario.WORKSPACE
WILD = st.one_of(IN_BOUNDS, st.sampled_from([1e300, -1e300, 1.7976931348623157e308, 100.000001]))


@st.composite
def scenarios(draw) -> dict:
    """A shipped scenario with its numbers pushed to the bounds, and in some beyond (``wild``)."""
    number = WILD if draw(st.booleans()) else IN_BOUNDS
    vector = st.lists(number, min_size=3, max_size=3)
    data = shipped(draw(st.sampled_from(["s1-vertical", "s3-obstacle-elbow", "s4-gaze"])))
    data["name"] = "fuzzed"
    data["dt"] = draw(st.one_of(st.sampled_from([0.005, 0.01, 0.1]), st.floats(1e-4, 1.0), st.just(5e-324)))
    data["trajectory"] = {
        "duration": draw(st.one_of(st.floats(0.01, 3.0), st.sampled_from([5e-324, 3600.0]))),
        "goal": {"offset": draw(vector)},
    }
    data["obstacles"] = [
        {"shape": "sphere", "center": draw(vector), "radius": radius}
        for radius in draw(st.lists(st.sampled_from([5e-324, 0.05, 10.0]), max_size=2))
    ]
    human = data.setdefault("human", {})
    human["eye"], human["gaze"] = draw(vector), draw(vector)
    human["beta"] = draw(st.sampled_from([0.0, 1000.0, 1e7]))
    data["manipulability"] = {
        "alpha": draw(st.sampled_from([0.0, 5000.0, 1e6])),
        "order": draw(st.sampled_from([1, 2])),
    }
    return data


@given(body=scenarios())
@settings(max_examples=40, deadline=None, derandomize=True, database=None, suppress_health_check=list(HealthCheck))
def test_extreme_but_finite_scenarios_load_and_run_without_a_server_error(app, body):
    with httpx.Client(base_url=app.url, timeout=30) as client:
        for path in ("/api/scenario", "/api/run"):
            response = client.post(path, json=body)
            label = f"POST {path} (extreme scenario) {response.status_code}"
            COUNTS[label] = COUNTS.get(label, 0) + 1
            assert response.status_code < 500, f"{path}: {response.status_code} {response.text[:2000]}"
            json.loads(response.content, parse_constant=refuse)
        time.sleep(0.05)  # a few periods of the loaded scenario
        state = client.get("/api/state")
        assert state.status_code == 200
        json.loads(state.content, parse_constant=refuse)


def test_the_loop_still_runs_after_fuzzing(app):
    print(f"schemathesis requests: {sum(COUNTS.values())} ({COUNTS})")
    assert sum(COUNTS.values()) > 100, COUNTS
    assert app.process.poll() is None, "the server died"
    with httpx.Client(base_url=app.url, timeout=10) as client:
        assert client.get("/api/state").json()["faults"] == 0  # no period or request failed unexpectedly
        # The fuzzer may have left expensive weights or a slow dt behind: the loop must still
        # run, and run at full rate once a normal scenario is loaded again.
        assert client.post("/api/scenario", json={"name": "s1-vertical"}).status_code == 200
        client.post("/api/control", json={"action": "play"})
        assert client.get("/api/health").json()["status"] == "ok"
    twin = AppProcess("--headless", "--scenario", "s1-vertical")  # never fuzzed, measured in the same window
    try:
        twin.wait_ready()
        after, reference = loop_rates([app.url, twin.url], 3.0)
    finally:
        twin.stop()
    print(f"loop rate after fuzzing: {after:.1f} Hz, an unfuzzed twin's meanwhile: {reference:.1f} Hz")
    assert after >= 0.9 * reference  # relative: the machine's other load slows both
