"""The person as a tracker shows them: recorded motion seen through a noisy, late sensor, the
estimate in the loop, the protective stop, and a person who walks up and stops (docs/method.md
§10.1, §10.2; docs/scenarios.md)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_ssm import separation_of

from solver import runner, scenario
from solver.controller import FALLBACK_STATUSES
from solver.offline_person import OfflinePerson
from solver.person import PARTS

pytestmark = pytest.mark.slow


def true_capsules(person: OfflinePerson, t: float) -> list[tuple[np.ndarray, np.ndarray, float]]:
    body = person.true(t).figure()
    return [
        (body.joints[a], body.joints[b], body.radii[key])
        for _, key, a, b in PARTS
        if a in body.joints and b in body.joints
    ]


def check_against_the_true_person(loaded: scenario.Scenario, result: dict) -> tuple[int, int]:
    """S ≥ S_p − 1 mm against the true person, by coal, at every period in which the robot
    approaches them (v_r > 1 mm/s), with the true person's speed toward the robot; returns
    (periods checked, periods approaching)."""
    person, values = OfflinePerson(loaded), loaded.data["ssm"]
    q, qd, eps = np.array(result["q"]), np.array(result["qd"]), 1e-5
    approaching = 0
    for k in range(len(q) - 1):
        t = result["t"][k]
        capsules = true_capsules(person, t)
        S, _, _ = separation_of(loaded.robot, q[k], capsules)
        v_r = (S - separation_of(loaded.robot, q[k] + eps * qd[k], capsules)[0]) / eps
        if v_r <= 1e-3:
            continue
        approaching += 1
        later = true_capsules(person, t + eps)  # the person's own approach, by differences
        v_h = max(0.0, (S - separation_of(loaded.robot, q[k], later)[0]) / eps)
        t_r, a = values["reaction_time"], values["deceleration"]
        S_p = v_h * (t_r + v_r / a) + v_r * t_r + v_r**2 / (2 * a) + values["intrusion"] + values["uncertainty"]
        assert S >= S_p - 1e-3, f"t = {t:.2f} s: S = {S:.4f} m < S_p = {S_p:.4f} m (v_r {v_r:.3f}, v_h {v_h:.3f})"
    return len(q) - 1, approaching


@pytest.mark.parametrize("name", ["s7-recorded-walk", "s8-reach"])
def test_a_recorded_person_through_the_sensor_gives_no_fallback(name):
    result = runner.run(scenario.read(name))
    assert result["summary"]["fallbacks"] == 0
    assert result["summary"]["final_position_error"] < 1e-3  # the goal reached after the stops
    estimated, true = np.array(result["human_speed_estimated"]), np.array(result["human_speed_true"])
    assert true.max() > 1.0  # the recording moves ...
    assert np.corrcoef(estimated, true)[0, 1] > 0.5  # ... and the estimate follows it


@pytest.mark.parametrize("name", ["s7-recorded-walk", "s8-reach"])
def test_a_recorded_person_through_the_sensor_keeps_the_protective_distance(name):
    loaded = scenario.read(name)
    result = runner.run(loaded)
    periods, approaching = check_against_the_true_person(loaded, result)
    assert approaching > periods // 20, "the arm hardly moved toward the person: the check checked little"


@pytest.mark.xfail(
    strict=True,
    reason="the estimate reads the punch's 7.6 m/s wrist late (50 ms latency and the filter's lag): "
    "at t = 1.77 s S is 5 mm short of S_p while the arm still moves toward the person at 6 cm/s",
)
def test_the_full_speed_punch_keeps_the_protective_distance():
    """s8's reach at the clip's own speed: where the estimate stops keeping up."""
    data = copy.deepcopy(scenario.read("s8-reach").data)
    data["human"]["recording"]["rate"] = 1.0
    loaded = scenario.validate(data)
    check_against_the_true_person(loaded, runner.run(loaded))


def test_the_reach_is_met_by_a_protective_stop_that_resumes_by_itself():
    result = runner.run(scenario.read("s8-reach"))
    status = result["status"][:-1]
    first = status.index("protective_stop")
    last = len(status) - 1 - status[::-1].index("protective_stop")
    assert 20 < last - first and "ok" in status[last:]  # it holds, then goes on by itself
    scale = np.array(result["speed_scale"][:-1])
    assert np.all(scale[np.array(status) == "protective_stop"] == 0.0)  # the trajectory's clock held
    speed = np.linalg.norm(np.diff(np.array(result["ee_position"]), axis=0), axis=1) / 0.01
    assert speed[first + 30 : last].max() < 1e-3  # held still, braked within 0.3 s


WALK_UP = scenario.read("s7-recorded-walk").data


def walk_up(speed: float, stop_gap: float, phase: float, noise: float) -> dict:
    """Baxter's right arm on its back-and-forth path; a person (the standing body) walks straight
    at the hand at ``speed`` [m/s] and stops ``stop_gap`` [m] (surface to surface, about) from
    where the hand's path passes, tracked at 30 Hz with ``noise`` [m] and 50 ms latency; the
    walk starts ``phase`` [s] into the path."""
    data = copy.deepcopy(WALK_UP)
    data["name"] = "walk-up"
    hand_x, y = 0.55, -0.89  # the path's far end in front of the arm, and its line
    torso, distance = 0.194, 1.2
    stand_x = hand_x + 0.06 + torso + stop_gap
    start_x = stand_x + distance
    body = {
        "head": [start_x, y, 0.62],
        "neck": [start_x, y, 0.45],
        "pelvis": [start_x, y, -0.05],
        "shoulder_left": [start_x, y - 0.2, 0.4],
        "shoulder_right": [start_x, y + 0.2, 0.4],
    }
    duration = distance / speed
    data["human"] = {
        "eye": [start_x - 0.05, y, 0.64],
        "gaze": [-1.0, 0.0, -0.4],
        "body": body,
        "motion": [{"from": phase, "to": phase + duration, "velocity": [-speed, 0.0, 0.0]}],
        "sensor": {"rate": 30.0, "noise": noise, "latency": 0.05, "dropout": 0.0, "seed": 1},
    }
    data["trajectory"] = {"waypoints": WALK_UP["trajectory"]["waypoints"][:2]}
    data["collision"] = {"d_s": 0.05}
    return data


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    speed=st.floats(0.3, 1.6),
    stop_gap=st.floats(0.08, 0.4),
    phase=st.floats(0.0, 2.5),
)
def test_a_person_who_walks_up_and_stops_outside_d_s_causes_no_fallback(speed, stop_gap, phase):
    """At any approach speed from 0.3 to 1.6 m/s, wherever the arm is on its path, a person who
    stops outside d_s meets slowdowns and protective stops, never a fallback; no period moves the
    robot toward them faster than v_max(S), and no command jumps beyond the acceleration limits."""
    loaded = scenario.validate(walk_up(speed, stop_gap, phase, 0.01))
    result = runner.run(loaded)
    fell_back = [s for s in result["status"] if s in FALLBACK_STATUSES]
    assert fell_back == [], f"{len(fell_back)} fallback periods: {sorted(set(fell_back))}"
    qd = np.array(result["qd"][:-1])
    jumps = np.abs(np.diff(np.vstack([np.zeros(loaded.robot.nv), qd]), axis=0)) / loaded.dt
    assert np.all(jumps <= loaded.robot.a_max * (1 + 1e-9) + 1e-9)
    check_against_the_true_person(loaded, result)


def test_a_standing_person_under_three_centimetres_of_noise_is_never_a_protective_stop():
    """A person standing still beside the working arm, 3 cm of tracker noise at 30 Hz."""
    data = walk_up(1.0, 0.3, 100.0, 0.03)  # the walk starts after the run: they stand where they start
    start_x = data["human"]["body"]["pelvis"][0]
    shift = 0.35 - (start_x - 0.55 - 0.06 - 0.194)  # stand 0.35 m from the path's end
    for joint in data["human"]["body"].values():
        joint[0] += shift
    data["human"]["eye"][0] += shift
    result = runner.run(scenario.validate(data))
    assert "protective_stop" not in result["status"] and result["summary"]["fallbacks"] == 0
    assert np.percentile(result["human_speed_estimated"], 95) < 0.2


def test_a_person_who_steps_into_the_arm_is_a_protective_stop_never_a_fault():
    """Tracked at 30 Hz, a person walks at 1 m/s into the arm's workspace, through where the hand
    works, stands there and walks back out: the arm holds in a protective stop, nothing latches,
    and it resumes by itself and reaches its goal once they have left."""
    data = walk_up(1.0, -0.25, 0.5, 0.01)  # they stop with the torso 25 cm past the hand's path
    (walk,) = data["human"]["motion"]
    back = {"from": walk["to"] + 1.0, "to": walk["to"] + 1.0 + (walk["to"] - walk["from"]), "velocity": [1.0, 0.0, 0.0]}
    data["human"]["motion"] = [walk, back]
    data["trajectory"] = {"waypoints": WALK_UP["trajectory"]["waypoints"]}  # long enough to resume after
    result = runner.run(scenario.validate(data))
    status = result["status"]
    assert "protective_stop" in status
    assert "fault_latched" not in status and "stopped" not in status
    assert result["summary"]["fallbacks"] == 0
    last = len(status) - 1 - status[::-1].index("protective_stop")
    assert result["t"][last] < back["to"] + 2.0 and "ok" in status[last:]  # resumed on its own
    assert result["summary"]["final_position_error"] < 1e-3
