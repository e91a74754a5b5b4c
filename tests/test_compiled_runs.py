"""Whole offline runs in the core (core/run.cpp) against the Python loop of solver/runner.py, their
oracle: the trajectory, and every shipped and test scenario's result row by row."""

import copy
import json
from unittest import mock

import numpy as np
import pinocchio as pin
import pytest

from solver import compiled, offline_person, runner, scenario
from solver.controller import Controller
from solver.errors import PlantError
from solver.robots import BUILT_IN, load_robot
from solver.trajectory import Segment, Trajectory, trajectory_from_spec
from tests.conftest import shipped
from tests.test_compiled import PERSON_RUNS, VARIANTS, with_sections

pytestmark = pytest.mark.slow

# The result's per-period metrics, compared within METRIC_TOLERANCE (absolute or relative: the
# view angle is in degrees); q within Q_TOLERANCE [rad],
# and qd, whose period moves q by dt·qd, within Q_TOLERANCE / dt: the two paths' QP solves agree to
# ProxQP's tolerance, not to rounding (6.2e-8 rad/s at most, in s2's approach to the singularity).
METRICS = (
    "ee_position",
    "ref_position",
    "ref_orientation",
    "manipulability",
    "manipulability_normalized",
    "gaze_distance",
    "min_obstacle_distance",
    "human_separation",
    "protective_distance",
    "speed_scale",
    "view_angle",
)
Q_TOLERANCE = 1e-8
# The metrics are functions of q with slopes about 1 (the arm's reach is about 1 m): q's tolerance
# is theirs. Two paths' ProxQP solves agree to its own tolerance, and a linear gaze term's q to
# about 2e-9 in some periods.
METRIC_TOLERANCE = Q_TOLERANCE
# A plant run's contact summary, compared by assert_same_plant_result (forces within 1e-6 relative:
# MuJoCo's contact forces of the two paths sum in their own orders).
CONTACT_SUMMARY = ("max_contact_force", "contact_periods", "person_contacts", "contact_limit_exceeded")


def pose(rng) -> pin.SE3:
    return pin.SE3(pin.Quaternion(*rng.normal(size=4)).normalized().toRotationMatrix(), rng.normal(size=3))


def assert_same_pose(core_pose, expected: pin.SE3) -> None:
    rotation, translation = core_pose
    np.testing.assert_allclose(rotation, expected.rotation, rtol=0, atol=1e-14)
    np.testing.assert_allclose(translation, expected.translation, rtol=0, atol=1e-14)


def test_the_compiled_trajectory_samples_the_python_one():
    rng = np.random.default_rng(3)
    poses = [pose(rng) for _ in range(4)]
    trajectory = Trajectory([Segment(a, b, d) for a, b, d in zip(poses, poses[1:], (0.5, 1.25, 2.0))])
    core = compiled.compiled_trajectory(trajectory)
    assert core.duration == trajectory.duration
    ends = np.cumsum([0.5, 1.25, 2.0])
    times = np.concatenate((np.linspace(-1.0, 5.0, 301), ends, np.nextafter(ends, 0), np.nextafter(ends, 9)))
    for t in times:
        assert_same_pose(core.sample(t), trajectory.sample(t))
        assert_same_pose(core.reversed().sample(t), trajectory.reversed().sample(t))


def test_the_compiled_trajectory_of_a_scenario_with_waypoints():
    start = pose(np.random.default_rng(4))
    spec = {
        "waypoints": [
            {"goal": {"offset": [0.1, 0.0, 0.05]}, "duration": 1.0},
            {"goal": {"position": [0.4, 0.2, 0.3], "orientation": [0.0, 1.0, 0.0, 0.0]}, "duration": 2.0},
        ]
    }
    trajectory = trajectory_from_spec(start, spec)
    core = compiled.compiled_trajectory(trajectory)
    for t in np.linspace(-0.5, 3.5, 81):
        assert_same_pose(core.sample(t), trajectory.sample(t))


def test_a_trajectory_the_core_cannot_follow_is_refused():
    start = pin.SE3.Identity()
    with pytest.raises(ValueError, match="duration"):
        compiled.compiled_trajectory(Trajectory([Segment(start, start, 0.0)]))
    with pytest.raises(ValueError, match="finite"):
        compiled.compiled_trajectory(Trajectory([Segment(start, pin.SE3(np.eye(3), np.full(3, np.nan)), 1.0)]))
    with pytest.raises(ValueError, match="segment"):
        compiled._core.Trajectory(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))


def both_paths(data: dict) -> tuple[dict, dict]:
    """The result of ``data`` from the Python loop with the Python period, and from the default
    controller; checks that the latter was compiled as a whole (no period runs through
    Controller.step then), or, for a person seen through a sensor or recorded (whose body changes
    shape between periods), that it looped over compiled periods."""
    make = lambda *args, **kwargs: Controller(*args, backend="python", **kwargs)  # noqa: E731
    with mock.patch.object(runner, "Controller", make):
        python = runner.run(scenario.validate(copy.deepcopy(data)))
    with (
        mock.patch.object(
            compiled.CompiledPeriod, "run", autospec=True, side_effect=compiled.CompiledPeriod.run
        ) as run,
        mock.patch.object(Controller, "step", autospec=True, side_effect=Controller.step) as step,
    ):
        loaded = scenario.validate(copy.deepcopy(data))
        core = runner.run(loaded)
    whole = not offline_person.sensed(loaded)
    assert run.call_count == whole, "the compiled run did not run" if whole else "a sensed person's run ran whole"
    assert (step.call_count == 0) == whole
    return python, core


def kinds(value):
    """The JSON types of ``value``, recursively: what a result file holds."""
    if isinstance(value, dict):
        return {key: kinds(v) for key, v in value.items()}
    if isinstance(value, list):
        return [kinds(v) for v in value]
    return type(value).__name__


def numbers(values) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], float)


def assert_same_result(python: dict, core: dict) -> None:
    assert kinds(json.loads(json.dumps(core))) == kinds(json.loads(json.dumps(python)))
    assert core["status"] == python["status"]
    np.testing.assert_allclose(np.array(core["q"]), np.array(python["q"]), rtol=0, atol=Q_TOLERANCE)
    dt = python["t"][1] - python["t"][0]
    np.testing.assert_allclose(np.array(core["qd"]), np.array(python["qd"]), rtol=0, atol=Q_TOLERANCE / dt)
    np.testing.assert_array_equal(core["t"], python["t"])
    for key in METRICS:
        expected = np.array([numbers(v) if isinstance(v, list) else np.nan if v is None else v for v in python[key]])
        actual = np.array([numbers(v) if isinstance(v, list) else np.nan if v is None else v for v in core[key]])
        np.testing.assert_allclose(actual, expected, rtol=METRIC_TOLERANCE, atol=METRIC_TOLERANCE, err_msg=key)
    for key, value in python["summary"].items():
        if key != "median_solve_time_us" and key not in CONTACT_SUMMARY:
            expected = value if value is None else pytest.approx(value, rel=0, abs=METRIC_TOLERANCE)
            assert core["summary"][key] == expected, key


@pytest.mark.parametrize("name", scenario.shipped())
def test_shipped_scenarios_give_the_same_result(name):
    assert_same_result(*both_paths(scenario.read(name).data))


@pytest.mark.parametrize("variant", VARIANTS)
def test_test_scenarios_give_the_same_result(variant):
    name, sections = VARIANTS[variant]
    assert_same_result(*both_paths(with_sections(shipped(name), **sections)))


def test_moving_obstacles_a_box_and_a_still_body_give_the_same_result():
    base = shipped("s3-obstacle-elbow")
    ball = dict(base["obstacles"][0], center=[0.6, -0.3, 0.62], velocity=[-0.03, -0.03, 0.0])
    box = {"id": "box", "shape": "box", "center": [0.75, -0.35, 0.3], "size": [0.2, 0.1, 0.1], "velocity": [0, 0.02, 0]}
    gaze = shipped("s4-gaze")["human"]
    body = {"head": gaze["eye"], "neck": [1.2, -0.9, 0.45], "pelvis": [1.2, -0.9, 0.0], "elbow_left": [0.9, -0.6, 0.3]}
    data = dict(base, obstacles=[ball, box], human=dict(gaze, body=body))
    assert_same_result(*both_paths(data))


def test_both_hands_of_baxter_give_the_same_result():
    data = {
        "name": "both",
        "robot": "baxter_both",
        "q0": list(BUILT_IN["baxter_both"].q_home),
        "trajectory": {"duration": 1.0, "goal": {"offset": [0.05, 0.0, 0.05]}},
        "manipulability": {"alpha": 5000.0},
    }
    assert_same_result(*both_paths(data))


@pytest.mark.parametrize("name", PERSON_RUNS)
def test_the_persons_runs_with_monitoring_or_a_walk_give_the_same_result(name):
    """s5-coworker and the person's runs of tests/test_ssm.py and tests/test_person.py: a walking
    person, speed and separation monitoring on (S, S_p and the speed scale among the metrics)."""
    python, core = both_paths(PERSON_RUNS[name])
    assert_same_result(python, core)
    data = scenario.validate(copy.deepcopy(PERSON_RUNS[name])).data
    protective = numbers(core["protective_distance"])
    if data["ssm"]["enabled"]:  # the core monitored every period: S_p measured [m], and it slowed the arm
        assert np.all(np.isfinite(protective)) and np.all(protective > 0), protective
        assert core["summary"]["ssm_periods"] > 0 and np.nanmin(numbers(core["speed_scale"])) < 1
    else:
        assert np.all(np.isnan(protective))  # nothing monitored, nothing reported
    if data["human"].get("motion"):  # the person the core measured walked: S changed on the way
        assert np.ptp(numbers(core["human_separation"])) > 0.05


def test_a_run_the_core_cannot_make_is_refused_naming_the_input():
    controller = Controller(load_robot("baxter_right"), 0.01, backend="compiled")
    still = compiled.compiled_trajectory(Trajectory([Segment(pin.SE3.Identity(), pin.SE3.Identity(), 1.0)]))
    inputs = dict(
        trajectories=[still],
        q0=np.zeros(7),
        dt=0.01,
        steps=3,
        obstacles=np.zeros((0, 29)),
        has_human=True,
        eye=np.zeros(3),
        gaze=np.ones(3),
        parts=np.array([[1.0, 0, 0, 1.0, 0, 0, 0.1, 0, 0, 0, 0]]),
        measured=True,
        offsets=np.zeros((4, 3)),
        velocities=np.zeros((4, 3)),
    )
    for change, field in (
        ({"trajectories": [still, still]}, "trajectory"),
        ({"q0": np.zeros(6)}, "q0"),
        ({"dt": np.nan}, "dt"),
        ({"steps": -1}, "steps"),
        ({"obstacles": np.zeros((1, 25))}, "obstacles"),
        ({"eye": np.zeros(2)}, "eye"),
        ({"parts": np.zeros((1, 6))}, "parts"),
        ({"parts": np.zeros((0, 11))}, "parts"),
        ({"offsets": np.zeros((3, 3))}, "offsets"),
        ({"velocities": np.zeros((4, 2))}, "velocities"),
    ):
        with pytest.raises(ValueError, match=field):
            controller.compiled.core.run(**(inputs | change))


# The plant's runs: the core steps MuJoCo (core/plant/mujoco_plant.cpp) as solver/plant.py does.
PLANTS = {
    "position servo": {"kind": "mujoco"},
    "latency and noise": {"kind": "mujoco", "latency": 0.03, "encoder_noise": 5e-4, "seed": 7},
    "velocity servo": {"kind": "mujoco", "servo": "velocity"},
}


def assert_same_plant_result(python: dict, core: dict) -> None:
    assert_same_result(python, core)
    np.testing.assert_allclose(np.array(core["q_command"]), np.array(python["q_command"]), rtol=0, atol=Q_TOLERANCE)
    np.testing.assert_allclose(core["contact_force"], python["contact_force"], rtol=1e-6, atol=1e-6)
    assert core["contact_with"] == python["contact_with"]
    mine, theirs = core["summary"], python["summary"]
    assert mine["max_contact_force"] == pytest.approx(theirs["max_contact_force"], rel=1e-6, abs=1e-6)
    assert (mine["contact_periods"], mine["contact_limit_exceeded"]) == (
        theirs["contact_periods"],
        theirs["contact_limit_exceeded"],
    )
    assert mine["person_contacts"].keys() == theirs["person_contacts"].keys()
    for part, entry in theirs["person_contacts"].items():
        assert mine["person_contacts"][part] == {**entry, "max_force": pytest.approx(entry["max_force"], rel=1e-6)}


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("name", ["s3-obstacle-elbow", "s5-coworker", "p3-obstacle-elbow"])
def test_runs_on_the_mujoco_plant_give_the_same_result(name, plant):
    assert_same_plant_result(*both_paths(dict(shipped(name), plant=PLANTS[plant])))


def test_contacts_with_a_moving_box_and_a_walking_person_on_the_plant_give_the_same_result():
    """The largest contact per period, what it touched, and the world's mocap bodies moving: the
    arm pressed into a sinking lid and a person's forearm for hundreds of periods. Pressed this
    hard the closed loop is chaotic, and the Python period's rounding (numpy's, which varies
    with memory alignment at 1e-14 from run to run) grows to centimetres; so the reference is
    the Python plant stepped by the compiled period, which holds the plant alone to its oracle."""
    data = copy.deepcopy(shipped("p5-coworker"))
    data["human"]["motion"][1]["velocity"] = [-0.5, 0.0, 0.0]  # they step into the arm
    hand = load_robot("panda").ee_pose(np.array(data["q0"])).translation
    lid = {"id": "lid", "shape": "box", "center": (hand + [0.0, -0.1, 0.12]).tolist(), "size": [0.3, 0.3, 0.04]}
    lid["velocity"] = [0.0, 0.0, -0.02]
    unguarded = {"collision": {"enabled": False}, "ssm": {"enabled": False}, "plant": PLANTS["latency and noise"]}
    data = scenario.validate(dict(data, obstacles=[lid], **unguarded)).data
    with mock.patch.object(compiled, "plant_available", lambda: False):
        python = runner.run(scenario.validate(copy.deepcopy(data)))
    with mock.patch.object(
        compiled.CompiledPeriod, "run", autospec=True, side_effect=compiled.CompiledPeriod.run
    ) as run:
        core = runner.run(scenario.validate(copy.deepcopy(data)))
    assert run.call_count == 1
    assert_same_plant_result(python, core)
    touched = set(core["contact_with"]) - {None}
    assert "lid" in touched and any(w.startswith("person.") for w in touched), touched


def test_a_plant_that_goes_unstable_in_the_core_raises_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo logs its warning to MUJOCO_LOG.TXT in the working folder
    build = runner._plant

    def unstable(*args):
        plant = build(*args)
        plant.data.qvel[:] = np.nan
        return plant

    monkeypatch.setattr(runner, "_plant", unstable)
    with pytest.raises(PlantError, match=r"unstable at t = 0\.0\d\d s \(mjWARN_BADQVEL"):
        runner.run(scenario.validate(dict(shipped("s1-vertical"), plant=PLANTS["position servo"])))
