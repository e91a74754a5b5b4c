"""The view cone: its distance against the closed form, its gradient against finite differences
(docs/method.md §8)."""

import numpy as np
import pytest

from solver import runner, scenario
from solver.geometry import closest_gaze_point
from solver.kinematics import KinematicState
from tests.conftest import shipped


def frame(rng):
    """A random eye, unit gaze and two unit vectors completing an orthonormal frame."""
    eye = rng.normal(size=3)
    axes, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return eye, axes[:, 0], axes[:, 1], axes[:, 2]


@pytest.mark.parametrize("half_angle", [0.0, 10.0, 15.0, 30.0, 60.0])
def test_the_cone_distance_is_the_closed_form_in_the_angle_to_the_axis(half_angle):
    """A point at range r and angle φ from the axis: 0 inside (φ ≤ θ), r·sin(φ − θ) to the side
    (θ < φ < θ + 90°), r beyond (the apex is the closest point)."""
    rng = np.random.default_rng(int(half_angle))
    theta = np.radians(half_angle)
    for _ in range(300):
        eye, u, e1, e2 = frame(rng)
        r, phi, psi = rng.uniform(0.01, 3.0), rng.uniform(0, np.pi), rng.uniform(0, 2 * np.pi)
        p = eye + r * (np.cos(phi) * u + np.sin(phi) * (np.cos(psi) * e1 + np.sin(psi) * e2))
        expected = 0.0 if phi <= theta else r * np.sin(phi - theta) if phi < theta + np.pi / 2 else r
        gaze = closest_gaze_point(p, eye, u * rng.uniform(0.1, 10.0), "cone", half_angle)
        assert gaze.distance == pytest.approx(expected, abs=1e-12)
        assert np.linalg.norm(p - gaze.point) == pytest.approx(expected, abs=1e-12)
        on = gaze.point - eye  # the closest point lies on the cone: at θ from the axis, or the apex
        if expected > 0 and np.linalg.norm(on) > 1e-9:
            angle = np.degrees(np.arctan2(np.linalg.norm(on - (on @ u) * u), on @ u))
            assert angle == pytest.approx(half_angle, abs=1e-6)


def test_the_cone_gradient_matches_finite_differences():
    rng = np.random.default_rng(7)
    h, checked = 1e-6, 0
    for _ in range(400):
        eye, u, _, _ = frame(rng)
        half_angle = rng.uniform(0.0, 60.0)
        p = eye + rng.normal(size=3)
        gaze = closest_gaze_point(p, eye, u, "cone", half_angle)

        def d(x, eye=eye, u=u, half_angle=half_angle):
            return closest_gaze_point(x, eye, u, "cone", half_angle).distance

        numeric = np.array([(d(p + h * e) - d(p - h * e)) / (2 * h) for e in np.eye(3)])
        w = p - eye
        phi = np.degrees(np.arccos(np.clip(w @ u / np.linalg.norm(w), -1, 1)))
        if min(abs(phi - half_angle), abs(phi - half_angle - 90)) < 0.01:
            continue  # a kink: the cone's surface, or where the apex takes over
        np.testing.assert_allclose(gaze.row, numeric, atol=1e-6)
        checked += 1
    assert checked > 350


def test_a_zero_half_angle_cone_is_the_ray():
    rng = np.random.default_rng(3)
    for _ in range(200):
        eye, gaze, p = rng.normal(size=(3, 3))
        cone, ray = closest_gaze_point(p, eye, gaze, "cone", 0.0), closest_gaze_point(p, eye, gaze, "ray")
        assert cone.distance == pytest.approx(ray.distance, abs=1e-12)
        np.testing.assert_allclose(cone.point, ray.point, atol=1e-12)
        np.testing.assert_allclose(cone.row, ray.row, atol=1e-12)


def test_the_gaze_terms_cone_gradient_in_joint_space_matches_finite_differences(robot):
    """∇d_hᵀ = row · J_p, the row the gaze term puts in its QP (docs/method.md §7, §8)."""
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(40):
        q = rng.uniform(robot.q_min, robot.q_max)
        eye, gaze, half_angle = rng.uniform(-1, 1, 3), rng.normal(size=3), rng.uniform(5.0, 40.0)
        state = KinematicState(robot, q)
        point = closest_gaze_point(state.p_ee, eye, gaze, "cone", half_angle)
        w, u = state.p_ee - eye, gaze / np.linalg.norm(gaze)
        angle = np.degrees(np.arctan2(np.linalg.norm(w - (w @ u) * u), w @ u))
        if point.distance < 1e-3 or min(abs(angle - half_angle), abs(angle - half_angle - 90)) < 0.5:
            continue  # inside, or at a kink

        def distance(x, eye=eye, gaze=gaze, half_angle=half_angle):
            return closest_gaze_point(KinematicState(robot, x).p_ee, eye, gaze, "cone", half_angle).distance

        h = 1e-6
        numeric = np.array([(distance(q + h * e) - distance(q - h * e)) / (2 * h) for e in np.eye(len(q))])
        np.testing.assert_allclose(point.row @ state.J[:3], numeric, atol=1e-7)
        checked += 1
    assert checked >= 15


def angle_to_gaze(p, eye, gaze):
    """The view angle by its definition: between the gaze and the eye → p direction [degrees]."""
    w = np.asarray(p) - eye
    return np.degrees(np.arccos(np.clip(w @ gaze / np.linalg.norm(w) / np.linalg.norm(gaze), -1.0, 1.0)))


@pytest.mark.parametrize("model", ["ray", "line", "cone"])
def test_every_model_reports_the_view_angle_of_every_period(model):
    data = shipped("s4-gaze")
    data["human"]["model"] = model
    result = runner.run(scenario.validate(data))
    eye, gaze = np.array(data["human"]["eye"]), np.array(data["human"]["gaze"])
    expected = [angle_to_gaze(p, eye, gaze) for p in result["ee_position"]]
    np.testing.assert_allclose(result["view_angle"], expected, atol=1e-6)
    without = runner.run(scenario.validate({k: v for k, v in data.items() if k != "human"}))
    assert set(without["view_angle"]) == {None} and set(without["human_separation"]) == {None}


def test_s6_the_cone_brings_the_hand_into_view_with_less_detour_than_the_ray():
    """In s6 the straight path stays 18–24° off the line of sight; the cone model takes the hand
    into the 15° cone (to within 0.05°) for over 2.5 s, the ray drags it much nearer the line and
    farther from the path."""
    data = shipped("s6-view-cone")
    eye, gaze = np.array(data["human"]["eye"]), np.array(data["human"]["gaze"])
    straight = runner.run(scenario.validate({**data, "relaxation": {"enabled": False}}))
    assert min(angle_to_gaze(p, eye, gaze) for p in straight["ee_position"]) > 17.5
    cone = runner.run(scenario.validate(data))
    angles = np.array([angle_to_gaze(p, eye, gaze) for p in cone["ee_position"]])
    in_view = angles <= 15.05
    assert cone["summary"]["fallbacks"] == 0 and in_view.sum() * 0.01 > 2.5
    assert np.all(np.array(cone["gaze_distance"])[angles < 14.99] == 0.0)  # inside the cone d_h is zero
    ray = runner.run(scenario.validate({**data, "human": {**data["human"], "model": "ray"}}))
    assert ray["summary"]["max_position_error"] > cone["summary"]["max_position_error"] + 0.05
    assert cone["summary"]["final_position_error"] < 1e-6
