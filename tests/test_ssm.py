"""Speed and separation monitoring (docs/method.md §10): the protective separation distance by
hand, the speed scale, and whole runs checked against an independent recomputation of the
separation from q[k] and the person's body (coal's capsule distances), never the controller's."""

import copy

import coal
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from solver import runner, scenario
from solver.controller import Controller
from solver.kinematics import KinematicState
from solver.person import Body
from solver.robots import load_robot
from solver.terms import Human, Period
from solver.terms.ssm import allowed_speed, protective_distance
from tests.conftest import Q_HOME, shipped

pytestmark = pytest.mark.slow

SSM = {"reaction_time": 0.1, "deceleration": 2.0, "intrusion": 0.0, "uncertainty": 0.05, "human_speed": 1.6}


@pytest.mark.parametrize(
    "v_r,v_h,values,expected",
    [
        # 1.6·(0.1 + 0.5/2) + 0.5·0.1 + 0.25/4 + 0 + 0.05 = 0.56 + 0.05 + 0.0625 + 0.05
        (0.5, 1.6, SSM, 0.7225),
        # 0.8·(0.2 + 0.25/1) + 0.25·0.2 + 0.0625/2 + 0.2 + 0.1 = 0.36 + 0.05 + 0.03125 + 0.3
        (0.25, 0.8, {**SSM, "reaction_time": 0.2, "deceleration": 1.0, "intrusion": 0.2, "uncertainty": 0.1}, 0.74125),
        # a still person and a still robot: C + Z only
        (0.0, 0.0, {**SSM, "intrusion": 0.15}, 0.2),
        # moving away counts as still: 1.0·0.1 + 0.05
        (-0.3, 1.0, SSM, 0.15),
    ],
)
def test_the_protective_distance_against_values_computed_by_hand(v_r, v_h, values, expected):
    assert protective_distance(v_r, v_h, values) == pytest.approx(expected, abs=1e-12)


def test_the_allowed_speed_is_the_root_of_the_protective_distance():
    rng = np.random.default_rng(0)
    for _ in range(200):
        values = {
            **SSM,
            "reaction_time": rng.uniform(0, 0.5),
            "deceleration": rng.uniform(0.2, 10),
            "intrusion": rng.uniform(0, 0.3),
        }
        v_h, d = rng.uniform(0, 2), rng.uniform(0, 2)
        v = float(allowed_speed(np.array(d), np.array(v_h), values))
        if d <= protective_distance(0.0, v_h, values):
            assert v == 0.0  # no margin even at rest: the robot may not approach at all
        else:
            assert v > 0 and protective_distance(v, v_h, values) == pytest.approx(d, abs=1e-12)


# -- whole runs, checked from q[k] and the body alone -------------------------------------------------


def capsule_transform(a, b):
    """coal's capsule frame: centred between a and b, its z axis along b − a."""
    axis = b - a
    length = np.linalg.norm(axis)
    z = axis / length if length > 1e-12 else np.array([0.0, 0.0, 1.0])
    x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return coal.Transform3s(np.column_stack([x, np.cross(z, x), z]), (a + b) / 2), length


PARTS = [  # the body's parts and their radii, as docs/method.md §9 lists them
    ("head", "head", "head"),
    ("neck", "head", "neck"),
    ("torso", "neck", "pelvis"),
    ("shoulder", "neck", "shoulder_left"),
    ("upper_arm", "shoulder_left", "elbow_left"),
    ("forearm", "elbow_left", "wrist_left"),
    ("shoulder", "neck", "shoulder_right"),
    ("upper_arm", "shoulder_right", "elbow_right"),
    ("forearm", "elbow_right", "wrist_right"),
]
RADII = {"head": 0.106, "neck": 0.071, "torso": 0.194, "shoulder": 0.067, "upper_arm": 0.067, "forearm": 0.056}


def person_at(human: dict, t: float):
    """The body's capsules at time t [(a, b, r)] and the person's velocity then, from the scenario's
    joints and motion entries alone."""
    offset, velocity = np.zeros(3), np.zeros(3)
    for entry in human.get("motion", []):
        v = np.array(entry["velocity"])
        offset += v * np.clip(t - entry["from"], 0.0, entry["to"] - entry["from"])
        if entry["from"] <= t < entry["to"]:
            velocity = v
    joints = {"head": human["eye"], **human.get("body", {})}
    radii = {**RADII, **human.get("radii", {})}
    capsules = [
        (np.array(joints[a]) + offset, np.array(joints[b]) + offset, radii[key])
        for key, a, b in PARTS
        if a in joints and b in joints
    ]
    return capsules, (velocity if "motion" in human else None)


def separation_of(robot, q, capsules):
    """S, the robot's closest point and the person's, by coal."""
    state = KinematicState(robot, q)
    best = (np.inf, None, None)
    request = coal.DistanceRequest()
    for (a1, b1), r1 in zip(state.capsule_ends, robot.capsule_radii):
        tf1, l1 = capsule_transform(a1, b1)
        for a2, b2, r2 in capsules:
            if np.linalg.norm((a1 + b1 - a2 - b2) / 2) - (l1 + np.linalg.norm(b2 - a2)) / 2 - r1 - r2 > best[0]:
                continue  # not closer than the closest yet, whatever the capsules' orientations
            tf2, l2 = capsule_transform(a2, b2)
            result = coal.DistanceResult()
            d = coal.distance(coal.Capsule(float(r1), l1), tf1, coal.Capsule(float(r2), l2), tf2, request, result)
            if d < best[0]:
                best = (d, np.array(result.getNearestPoint1()), np.array(result.getNearestPoint2()))
    return best


def check_separation(data: dict, result: dict) -> tuple[int, int]:
    """S ≥ S_p − 1 mm at every period in which the robot approaches the person (v_r > 1 mm/s), and
    S ≥ d_s at each of them; returns (periods checked, periods approaching)."""
    loaded = scenario.validate(data)
    robot, values, d_s = loaded.robot, loaded.data["ssm"], loaded.data["collision"]["d_s"]
    q, qd, eps = np.array(result["q"]), np.array(result["qd"]), 1e-5
    approaching = 0
    for k in range(len(q) - 1):
        capsules, velocity = person_at(loaded.data["human"], result["t"][k])
        S, p_robot, p_person = separation_of(robot, q[k], capsules)
        v_r = (S - separation_of(robot, q[k] + eps * qd[k], capsules)[0]) / eps  # the person held still
        if v_r <= 1e-3:
            continue
        approaching += 1
        n = (p_person - p_robot) / np.linalg.norm(p_person - p_robot)
        v_h = values["human_speed"] if velocity is None else max(0.0, -n @ velocity)
        t_r, a = values["reaction_time"], values["deceleration"]
        S_p = v_h * (t_r + v_r / a) + v_r * t_r + v_r**2 / (2 * a) + values["intrusion"] + values["uncertainty"]
        assert S >= S_p - 1e-3, f"t = {result['t'][k]:.2f} s: S = {S:.4f} m < S_p = {S_p:.4f} m at v_r = {v_r:.3f} m/s"
        assert S >= d_s, f"t = {result['t'][k]:.2f} s: S = {S:.4f} m below d_s while the robot approaches"
    return len(q) - 1, approaching


def coworker(**changes):
    data = copy.deepcopy(shipped("s5-coworker"))
    for key, value in changes.items():
        data[key] = {**data.get(key, {}), **value}
    return data


def standing(x: float, y: float, face: float) -> dict:
    """A body standing at (x, y), facing the direction ``face`` [rad] in the horizontal plane."""
    f, s = np.array([np.cos(face), np.sin(face), 0]), np.array([-np.sin(face), np.cos(face), 0])
    c = np.array([x, y, 0.0])
    at = {
        "head": [0, 0, 0.62],
        "neck": [0, 0, 0.45],
        "pelvis": [0, 0, -0.05],
        "shoulder_left": [0, 0.2, 0.4],
        "elbow_left": [0.05, 0.25, 0.12],
        "wrist_left": [0.25, 0.2, 0.05],
        "shoulder_right": [0, -0.2, 0.4],
        "elbow_right": [0.05, -0.25, 0.12],
        "wrist_right": [0.25, -0.2, 0.05],
    }
    return {name: (c + u * f + v * s + [0, 0, w]).tolist() for name, (u, v, w) in at.items()}


SCENARIOS = {
    "s5-coworker": coworker(),
    "s5, a slow robot brake and a long latency": coworker(ssm={"reaction_time": 0.3, "deceleration": 0.8}),
    "a person standing still in front of the arm, the speed not measured (1.6 m/s)": {
        **coworker(),
        "human": {
            "eye": [1.27, -0.89, 0.64],
            "gaze": [-1.0, 0.0, -0.5],
            "body": standing(1.35, -0.89, np.pi),
        },
    },
    "a person beside the path, walking across it and back": {
        "name": "across",
        "q0": Q_HOME,
        "trajectory": {"duration": 5.0, "goal": {"offset": [0.15, 0.1, 0.1]}},
        "human": {
            "eye": [1.1, -1.35, 0.64],
            "gaze": [-0.5, 1.0, -0.4],
            "body": standing(1.1, -1.35, np.radians(120)),
            "motion": [
                {"from": 0.5, "to": 2.0, "velocity": [-0.1, 0.5, 0.0]},
                {"from": 2.3, "to": 3.3, "velocity": [0.1, -0.5, 0.0]},
            ],
        },
        "ssm": {"enabled": True},
    },
    "the elbow's self-motion (alpha 5e4, the hand held still) toward a forearm": {
        "name": "self-motion",
        "q0": Q_HOME,
        "trajectory": {"duration": 3.0, "goal": {"offset": [0.0, 0.0, 0.0]}},
        "manipulability": {"alpha": 5e4},  # the null space moves the elbow down and forward
        "human": {
            "eye": [1.1, -0.4, 0.6],
            "gaze": [-1.0, 0.0, -0.3],
            "body": {"elbow_left": [0.8, -0.42, 0.2], "wrist_left": [0.52, -0.44, 0.25]},
        },
        "ssm": {"enabled": True, "human_speed": 0.3},
    },
    "the head alone, still, in front of the hand": {
        "name": "head",
        "q0": Q_HOME,
        "trajectory": {"duration": 3.0, "goal": {"offset": [0.15, 0.0, 0.05]}},
        "human": {"eye": [0.8, -0.89, 0.0], "gaze": [-1.0, 0.0, 0.0]},
        "ssm": {"enabled": True, "human_speed": 0.5},
    },
}


@pytest.mark.parametrize("name", SCENARIOS)
def test_the_robot_never_approaches_closer_than_the_protective_distance(name):
    data = SCENARIOS[name]
    result = runner.run(scenario.validate(data))
    periods, approaching = check_separation(data, result)
    assert approaching > periods // 10, "the robot hardly approached the person: the check checked little"
    assert result["summary"]["ssm_periods"] > 0


def test_s5_slows_stops_resumes_and_reaches_its_goal_without_a_fallback():
    data = shipped("s5-coworker")
    result = runner.run(scenario.validate(data))
    status, scale = result["status"][:-1], np.array(result["speed_scale"][:-1])
    assert result["summary"]["fallbacks"] == 0
    first_slow = status.index("ssm_slowdown")
    first_stop = status.index("protective_stop")
    last_stop = len(status) - 1 - status[::-1].index("protective_stop")
    assert first_slow < first_stop < last_stop  # it slows before it stops ...
    assert 0 < scale[first_slow] < 1 and np.all(
        scale[first_stop : last_stop + 1][np.array(status[first_stop : last_stop + 1]) == "protective_stop"] == 0
    )
    assert last_stop - first_stop >= 150  # ... stays stopped while the person stands within reach ...
    assert "ok" in status[last_stop:] and scale[-1] == 1.0  # ... and resumes, on its own, once they leave
    speed = np.linalg.norm(np.diff(np.array(result["ee_position"]), axis=0), axis=1) / data.get("dt", 0.01)
    assert speed[first_stop + 20 : last_stop - 20].max() < 1e-3  # held still
    goal = KinematicState(
        scenario.validate(data).robot, np.array(data["q0"])
    ).p_ee  # the last waypoint: back to the start
    assert np.linalg.norm(np.array(result["ee_position"][-1]) - goal) < 1e-3
    assert np.array(result["ee_position"])[last_stop:, 0].max() > goal[0] + 0.149  # the delayed forward leg, done


def test_the_speed_scale_is_one_far_away_and_zero_when_the_margin_is_gone():
    """A controller period with the person far away, then with the person closer than S_p(0)."""
    robot = load_robot("baxter_right")
    state = KinematicState(robot, np.array(Q_HOME))
    target = pin.SE3(state.R_ee, state.p_ee + [1e-4, 0, 0])  # toward +x at 1 cm/s, from rest
    body = {"neck": [0.0, 0.0, 0.45], "pelvis": [0.0, 0.0, -0.05]}
    for gap, expected, status in [(1.0, 1.0, "ok"), (0.12, 0.0, "protective_stop")]:
        controller = Controller(
            robot, 0.01, {"ssm": {"enabled": True}, "collision": {"enabled": False}}, backend="python"
        )
        # the torso (radius 0.194) in front of the hand, ``gap`` beyond the closest robot capsule
        centre = state.p_ee + [gap + 0.194 + 0.1, 0, 0]
        joints = {k: (np.array(v) + centre * [1, 1, 0]).tolist() for k, v in body.items()}
        human = Human(centre + [0, 0, 0.6], np.array([-1.0, 0, 0]), Body.from_dict(joints))
        period = Period(t=1.0, dt=0.01, duration=2.0, target=target, human=human)
        command = controller.step(np.array(Q_HOME), period)
        assert command.time_scale == expected and command.status == status
        watch = command.info["separation"]
        assert watch.approach(command.qd) <= 1e-9 or expected == 1.0


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31), nan=st.booleans(), measured=st.booleans())
def test_with_a_body_near_the_arm_every_command_is_finite_and_within_the_box(seed, nan, measured):
    """Random configurations, a body anywhere near the arm, walking or not, random monitoring
    parameters, a previous command at speed: never an exception, never NaN, always inside the
    joint box (docs/method.md §12, §10); a NaN joint reading brakes."""
    rng = np.random.default_rng(seed)
    robot = load_robot("baxter_right")
    q = rng.uniform(robot.q_min, robot.q_max)
    state = KinematicState(robot, q)
    centre = state.capsule_ends.reshape(-1, 3)[rng.integers(len(robot.capsule_radii) * 2)] + rng.normal(size=3) * 0.3
    body = Body.from_dict({k: (np.array(p) + centre).tolist() for k, p in standing(0, 0, rng.uniform(0, 6.3)).items()})
    velocity = rng.normal(size=3) if measured else None
    human = Human(centre + [0, 0, 0.6], rng.normal(size=3), body, velocity)
    values = {
        "ssm": {
            "enabled": True,
            "reaction_time": float(rng.uniform(0, 0.5)),
            "deceleration": float(rng.uniform(0.1, 10)),
            "intrusion": float(rng.uniform(0, 0.3)),
            "human_speed": float(rng.uniform(0, 2)),
        },
        "manipulability": {"alpha": float(rng.choice([0.0, 5000.0]))},
        "relaxation": {"enabled": bool(rng.integers(2))},
    }
    controller = Controller(robot, 0.01, values, backend="python")
    previous = rng.uniform(-0.5, 0.5, robot.nv) * robot.v_max
    controller.previous_qd = previous
    if nan:
        q = q.copy()
        q[rng.integers(robot.nv)] = np.nan
    target = pin.SE3(state.R_ee, state.p_ee + rng.uniform(-0.003, 0.003, 3))
    command = controller.step(q, Period(t=1.0, dt=0.01, duration=2.0, target=target, human=human))
    assert np.all(np.isfinite(command.qd)) and 0.0 <= command.time_scale <= 1.0
    assert np.all(np.abs(command.qd) <= robot.v_max)
    # the joint box of docs/method.md §3 (position, velocity and acceleration limits); a joint
    # without a reading brakes within its acceleration limit, and the period reports it (§12)
    lower, upper = controller.joint_limits.bounds(KinematicState(robot, q), 0.01, previous)
    known = np.isfinite(lower) & np.isfinite(upper)
    assert np.all(command.qd[known] >= lower[known]) and np.all(command.qd[known] <= upper[known])
    assert np.all(np.abs(command.qd - previous)[~known] <= robot.a_max[~known] * 0.01 + 1e-12)
    assert command.status == "stopped" or not nan


def test_a_first_joint_without_a_reading_with_a_person_present_brakes():
    """Every capsule unknown: no robot–person pair can be measured; the period brakes (§12)."""
    robot = load_robot("baxter_right")
    state = KinematicState(robot, np.array(Q_HOME))
    human = Human(state.p_ee + [0.5, 0, 0.3], np.array([-1.0, 0, 0]), Body.from_dict(standing(0.9, -0.89, np.pi)))
    controller = Controller(robot, 0.01, {"ssm": {"enabled": True}}, backend="python")
    controller.previous_qd = np.full(robot.nv, 0.1)
    q = np.array(Q_HOME)
    q[0] = np.nan
    command = controller.step(
        q, Period(t=1.0, dt=0.01, duration=2.0, target=pin.SE3(state.R_ee, state.p_ee), human=human)
    )
    assert command.status == "stopped" and np.all(np.isfinite(command.qd))
    assert command.qd[0] == 0.0  # 0.1 rad/s braked to rest: within a_max·T (20 rad/s² · 0.01 s)
