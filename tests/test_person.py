"""The person's body, its validation and its motion (docs/method.md §9, docs/scenarios.md)."""

import json

import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import lsq_linear

from solver import scenario
from solver.__main__ import main
from solver.controller import Controller
from solver.errors import ScenarioError
from solver.geometry import capsule_pairs, closest_points_swept, segment_pairs
from solver.kinematics import KinematicState
from solver.person import JOINTS, RADII, Body, Motion
from solver.robots import load_robot
from solver.terms import Human, Period
from tests.conftest import Q_HOME

EYE, GAZE = [1.0, -0.6, 0.6], [-1.0, 0.3, -0.3]
BODY = {
    "head": [1.05, -0.6, 0.62],
    "neck": [1.05, -0.6, 0.45],
    "pelvis": [1.05, -0.6, -0.05],
    "shoulder_left": [1.05, -0.4, 0.4],
    "elbow_left": [1.0, -0.35, 0.12],
    "wrist_left": [0.8, -0.35, 0.05],
    "shoulder_right": [1.05, -0.8, 0.4],
    "elbow_right": [1.05, -0.85, 0.12],
    "wrist_right": [1.05, -0.85, -0.12],
}
VALID = {
    "name": "person",
    "q0": Q_HOME,
    "trajectory": {"duration": 0.2, "goal": {"offset": [0, 0, 0.02]}},
    "human": {"eye": EYE, "gaze": GAZE, "body": BODY},
}


def test_a_full_body_has_a_head_sphere_and_eight_capsules_with_the_published_radii():
    capsules = Body.from_dict(BODY).capsules()
    assert capsules.names == (
        "head",
        "neck",
        "torso",
        "shoulder_left",
        "upper_arm_left",
        "forearm_left",
        "shoulder_right",
        "upper_arm_right",
        "forearm_right",
    )
    np.testing.assert_array_equal(capsules.ends[0, 0], capsules.ends[0, 1])  # the head: a sphere
    np.testing.assert_array_equal(capsules.ends[5], [BODY["elbow_left"], BODY["wrist_left"]])
    # docs/method.md §9: ANSUR II men, 95th percentile
    assert capsules.radius.tolist() == [0.106, 0.071, 0.194, 0.067, 0.067, 0.056, 0.067, 0.067, 0.056]


def test_a_part_needs_both_its_joints_and_radii_can_be_overridden():
    body = Body.from_dict({"elbow_left": [0, 0, 0], "wrist_left": [0.3, 0, 0], "neck": [0, 0, 0.5]}, {"forearm": 0.05})
    capsules = body.capsules()
    assert capsules.names == ("forearm_left",) and capsules.radius.tolist() == [0.05]


def test_without_a_body_the_person_is_the_head_sphere_at_the_eyes():
    capsules = Human(np.array(EYE), np.array(GAZE)).figure().capsules()
    assert capsules.names == ("head",) and capsules.radius.tolist() == [RADII["head"]]
    np.testing.assert_array_equal(capsules.ends[0], [EYE, EYE])
    headless = Human(np.array(EYE), np.array(GAZE), Body.from_dict({"neck": [1.0, -0.6, 0.45]}))
    np.testing.assert_array_equal(headless.figure().capsules().ends[1], [EYE, [1.0, -0.6, 0.45]])


def test_moving_the_person_moves_the_eyes_and_every_joint():
    offset = np.array([0.1, -0.2, 0.05])
    human = Human(np.array(EYE), np.array(GAZE), Body.from_dict(BODY), np.array([0.5, 0.0, 0.0])).moved(offset)
    np.testing.assert_allclose(human.eye, np.add(EYE, offset))
    for name in JOINTS:
        np.testing.assert_allclose(human.body.joints[name], np.add(BODY[name], offset))
    np.testing.assert_array_equal(human.gaze, GAZE)
    np.testing.assert_array_equal(human.velocity, [0.5, 0.0, 0.0])


def test_motion_entries_translate_the_person_at_their_velocity():
    motion = Motion(
        (
            {"from": 1.0, "to": 2.0, "velocity": [-0.5, 0.0, 0.0]},
            {"from": 3.0, "to": 3.5, "velocity": [0.0, 0.4, 0.0]},
        )
    )
    for t, offset, velocity in [
        (0.5, [0, 0, 0], [0, 0, 0]),
        (1.5, [-0.25, 0, 0], [-0.5, 0, 0]),
        (2.5, [-0.5, 0, 0], [0, 0, 0]),
        (3.25, [-0.5, 0.1, 0], [0, 0.4, 0]),
        (9.0, [-0.5, 0.2, 0], [0, 0, 0]),
    ]:
        np.testing.assert_allclose(motion.offset(t), offset, atol=1e-15)
        np.testing.assert_array_equal(motion.velocity(t), velocity)


def with_human(**keys):
    data = json.loads(json.dumps(VALID))
    data["human"].update(keys)
    return data


BAD = [
    (with_human(body={**BODY, "knee_left": [1, 0, 0]}), "human.body.knee_left"),
    (with_human(body={**BODY, "neck": [1.0, float("nan"), 0.4]}), "human.body.neck[1]"),
    (with_human(body={**BODY, "wrist_right": [100.01, 0.0, 0.0]}), "human.body.wrist_right[0]"),
    (with_human(body={**BODY, "wrist_right": [99.0, 0.0, 0.0]}), "human.body.wrist_right"),  # a 99 m forearm
    (with_human(body={**BODY, "elbow_left": [0.0, 0.0]}), "human.body.elbow_left"),
    (with_human(radii={"forearm": -0.05}), "human.radii.forearm"),
    (with_human(radii={"tail": 0.05}), "human.radii.tail"),
    (
        with_human(
            motion=[{"from": 0.0, "to": 2.0, "velocity": [0, 0, 0]}, {"from": 1.5, "to": 3.0, "velocity": [0, 0, 0]}]
        ),
        "human.motion[1].from",
    ),
    (with_human(motion=[{"from": 2.0, "to": 1.0, "velocity": [0, 0, 0]}]), "human.motion[0].to"),
    (with_human(motion=[{"from": 0.0, "to": 1.0, "velocity": [11.0, 0, 0]}]), "human.motion[0].velocity[0]"),
    (with_human(motion=[{"from": 0.0, "to": 20.0, "velocity": [6.0, 0, 0]}]), "human.motion[0].to"),
    (with_human(model="cone", half_angle=95.0), "human.half_angle"),
    ({**VALID, "human": {"body": BODY}}, "human.body"),
    ({**VALID, "ssm": {"deceleration": 0.0}}, "ssm.deceleration"),
    ({**VALID, "ssm": {"reaction_time": -0.1}}, "ssm.reaction_time"),
    ({**VALID, "ssm": {"speed": 1.0}}, "ssm.speed"),
]


@pytest.mark.parametrize("data,field", BAD, ids=[f for _, f in BAD])
def test_bad_person_exits_2_naming_the_field_and_writes_nothing(tmp_path, capsys, data, field):
    out, source = tmp_path / "r.json", tmp_path / "s.json"
    source.write_text(json.dumps(data))
    assert main(["run", str(source), "--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {field}:"), lines
    assert not out.exists()


def test_motion_entries_may_follow_each_other_and_the_person_is_validated_as_a_whole():
    motion = [{"from": 0.0, "to": 1.0, "velocity": [0.5, 0, 0]}, {"from": 1.0, "to": 2.0, "velocity": [-0.5, 0, 0]}]
    human = scenario.validate(with_human(motion=motion, radii={"torso": 0.2})).data["human"]
    assert human["motion"] == motion and human["radii"] == {"torso": 0.2} and human["body"] == BODY
    assert scenario.validate_body(BODY) == BODY
    with pytest.raises(ScenarioError, match=r"^person\.body\.head\[2\]"):
        scenario.validate_body({"head": [0, 0, "up"]}, "person.body")


# -- distances: the body's capsules and their sweep against brute force ---------------------------


def on_segment(p, a, b):
    """The parameter of p on segment a–b, and how far p is from the segment's line [m]."""
    d = b - a
    s = (p - a) @ d / (d @ d) if d @ d > 0 else 0.0
    return s, np.linalg.norm(p - (a + s * d))


def swept_cases(rng):
    for _ in range(150):
        yield rng.normal(size=(4, 3)), rng.normal(size=3)
    for _ in range(30):  # a sphere swept: a capsule
        a1, b1, c, w = rng.normal(size=(4, 3))
        yield np.array([a1, b1, c, c]), w
    for _ in range(30):  # swept along its own axis: a longer capsule
        a1, b1, a2, d = rng.normal(size=(4, 3))
        yield np.array([a1, b1, a2, a2 + d]), rng.uniform(-2, 2) * d
    for _ in range(30):  # the robot's segment through the swept parallelogram
        a2, d, w, e = rng.normal(size=(4, 3))
        x = a2 + rng.uniform(0.1, 0.9) * d + rng.uniform(0.1, 0.9) * w
        yield np.array([x - e, x + e, a2, a2 + d]), w
    for _ in range(30):  # the robot's segment parallel to the parallelogram, above it
        a2, d, w = rng.normal(size=(3, 3))
        lift = np.cross(d, w) * rng.uniform(0.05, 0.5)
        yield np.array([a2 + 0.3 * d + 0.2 * w + lift, a2 + 0.6 * d + 0.7 * w + lift, a2, a2 + d]), w


def test_the_swept_capsule_distance_is_exact_against_brute_force_sampling():
    """The closest points lie on the segment and on the parallelogram, and no sampled pair of
    points of the two is closer (docs/method.md §9)."""
    cases = list(swept_cases(np.random.default_rng(0)))
    ends, sweeps = np.array([c[0] for c in cases]), np.array([c[1] for c in cases])
    c1, c2 = closest_points_swept(ends, sweeps)
    grid = np.linspace(0, 1, 41)
    u, tau = (g.ravel() for g in np.meshgrid(grid, grid, indexing="ij"))
    for (a1, b1, a2, b2), w, p1, p2 in zip(ends, sweeps, c1, c2):
        s, off = on_segment(p1, a1, b1)
        assert -1e-9 <= s <= 1 + 1e-9 and off < 1e-9
        inside = lsq_linear(np.array([b2 - a2, w]).T, p2 - a2, bounds=(0.0, 1.0), method="bvls")  # (u, τ) in [0, 1]²
        assert np.linalg.norm(inside.fun) < 1e-9
        samples = a2 + u[:, None] * (b2 - a2) + tau[:, None] * w
        segment = a1 + grid[:, None] * (b1 - a1)
        sampled = np.linalg.norm(segment[:, None] - samples[None], axis=2).min()
        exact = np.linalg.norm(p2 - p1)
        assert exact <= sampled + 1e-12
        assert sampled - exact <= 0.5 / 40 * (np.linalg.norm(b1 - a1) + np.linalg.norm(b2 - a2) + np.linalg.norm(w))


@pytest.mark.slow
def test_robot_to_body_distances_match_brute_force_sampling():
    """Every (robot capsule, body part) distance, still and swept, against the two capsules'
    axes sampled densely, minus both radii."""
    robot = load_robot("baxter_right")
    rng = np.random.default_rng(5)
    grid = np.linspace(0, 1, 201)
    for _ in range(4):
        state = KinematicState(robot, rng.uniform(robot.q_min, robot.q_max))
        reach = state.capsule_ends.reshape(-1, 3).mean(axis=0)
        body = Body.from_dict({k: (np.array(p) - [1.05, -0.6, 0.3] + reach).tolist() for k, p in BODY.items()})
        for velocity in (None, rng.normal(size=3)):
            parts = (body if velocity is None else body.with_velocity(velocity)).obstacles(0.2)
            pairs = capsule_pairs(state.capsule_ends, robot.capsule_radii, parts, np.inf)
            assert len(pairs) == len(robot.capsule_radii) * len(parts)
            for i, j, d in zip(pairs.body, pairs.obstacle, pairs.distance):
                a1, b1 = state.capsule_ends[i]
                part = parts[j]
                axis = a1 + grid[:, None] * (b1 - a1)
                taus = grid if velocity is not None else [0.0]
                other = np.concatenate([part.a + tau * part.sweep + grid[:, None] * (part.b - part.a) for tau in taus])
                sampled = (
                    np.linalg.norm(axis[:, None] - other[None], axis=2).min() - robot.capsule_radii[i] - part.radius
                )
                assert d <= sampled + 1e-12 and sampled - d < 0.01


def test_the_damper_reacts_to_where_a_walking_person_will_be():
    """A forearm 0.2 m from the arm (beyond d_i = 0.15 m) walking toward it at 1 m/s: swept over
    T_r = 0.1 s it comes within 0.1–0.15 m, so the damper already has rows for it
    (docs/method.md §4, §9); still, or with no measured velocity, it has none."""
    robot = load_robot("baxter_right")
    q = np.array(Q_HOME)
    state = KinematicState(robot, q)
    toward = np.array([-1.0, 0.0, 0.0])  # the person walks along −x, toward the arm
    forearm = np.array([[0.9, -1.2, 0.0], [0.9, -0.5, 0.0]])
    for _ in range(20):  # moved along the walk until it is 0.2 m away
        gap = segment_pairs(state.capsule_ends, robot.capsule_radii, forearm[None], np.array([RADII["forearm"]]))
        forearm = forearm - toward * (0.2 - gap.distance.min())
    far_eye = np.array([5.0, -0.9, 0.6])  # the head far away: only the forearm counts
    body = Body.from_dict({"elbow_left": forearm[0].tolist(), "wrist_left": forearm[1].tolist()})
    for velocity, rows in ((None, False), (np.zeros(3), False), (toward, True)):
        controller = Controller(robot, 0.01, {"collision": {"d_i": 0.15}}, backend="python")
        human = Human(far_eye, -toward, body, velocity)
        period = Period(t=1.0, dt=0.01, duration=2.0, target=pin.SE3(state.R_ee, state.p_ee), human=human)
        pairs = controller.step(q, period).info["pairs"]
        assert (len(pairs) > 0) == rows
        if rows:
            assert 0.1 - 1e-9 <= pairs.distance.min() < 0.15
