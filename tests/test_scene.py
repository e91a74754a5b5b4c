"""Tests of the Viser scene on a local server with Baxter's right arm."""

from __future__ import annotations

import asyncio
import socket
import time

import numpy as np
import pinocchio as pin
import pytest
import viser
import viser.transforms as vtf
from viser import _messages

from app.scene import Scene, capsule_endpoints
from solver.robots import load_robot


def baxter_urdf():
    return load_robot("baxter_right").urdf_path


JOINTS = ["right_s0", "right_s1", "right_e0", "right_e1", "right_w0", "right_w1", "right_w2"]
OBSTACLES = [
    {"id": "ball", "shape": "sphere", "center": [0.8, -0.5, 0.1], "radius": 0.1},
    {
        "id": "table",
        "shape": "box",
        "center": [0.9, 0.0, -0.25],
        "size": [0.6, 1.2, 0.05],
        "orientation": [0.0, 0.0, 0.0, 2.0],
    },
    {"id": "pole", "shape": "capsule", "a": [0.6, -0.9, -0.2], "b": [0.7, -0.9, 0.4], "radius": 0.05},
]


class Recorder:
    """Drag callbacks that record their arguments."""

    def __init__(self) -> None:
        self.obstacle: list[tuple] = []
        self.human: list[tuple] = []
        self.goal: list[tuple] = []

    def calls(self) -> int:
        return len(self.obstacle) + len(self.human) + len(self.goal)


def local_server() -> viser.ViserServer:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    return viser.ViserServer(host="127.0.0.1", port=port, verbose=False)


@pytest.fixture(scope="module")
def setup():
    server = local_server()
    recorder = Recorder()
    scene = Scene(
        server,
        baxter_urdf(),
        JOINTS,
        on_obstacle_moved=lambda *args: recorder.obstacle.append(args),
        on_human_moved=lambda *args: recorder.human.append(args),
        on_goal_moved=lambda *args: recorder.goal.append(args),
    )
    yield server, scene, recorder
    server.stop()


def wait_for_callbacks(scene: Scene) -> None:
    """Returns once the drag callbacks queued so far have run."""
    scene._callbacks.submit(lambda: None).result(timeout=5)


def drag(server: viser.ViserServer, name: str, phase: str, position=None, wxyz=None) -> None:
    """Feeds the server the messages a browser sends while dragging a gizmo."""
    api = server.scene
    if phase == "start":
        coroutine = api._handle_transform_controls_drag_start(0, _messages.TransformControlsDragStartMessage(name))
    elif phase == "update":
        coroutine = api._handle_transform_controls_updates(
            0, _messages.TransformControlsUpdateMessage(name, tuple(wxyz), tuple(position))
        )
    else:
        coroutine = api._handle_transform_controls_drag_end(0, _messages.TransformControlsDragEndMessage(name))
    asyncio.run_coroutine_threadsafe(coroutine, server._event_loop).result(timeout=5)


def pinocchio_pose(q: np.ndarray, frame: str, joints: list[str] = JOINTS) -> pin.SE3:
    model = pin.buildModelFromUrdf(str(baxter_urdf()))
    data = model.createData()
    q_pin = pin.neutral(model)
    for name, value in zip(joints, q, strict=True):
        q_pin[model.joints[model.getJointId(name)].idx_q] = value
    pin.framesForwardKinematics(model, data, q_pin)
    return data.oMf[model.getFrameId(frame)]


def test_set_robot_matches_pinocchio(setup):
    _, scene, _ = setup
    scene.set_robot(np.zeros(7))
    zero_position, _ = scene.link_pose("right_hand_link")
    q = np.array([0.4, -0.6, 0.8, 1.1, -0.7, 0.9, 1.3])
    scene.set_robot(q)
    for link in ("right_hand_link", "right_gripper", "left_hand_link"):
        position, wxyz = scene.link_pose(link)
        expected = pinocchio_pose(q, link)
        np.testing.assert_allclose(position, expected.translation, atol=1e-6)
        np.testing.assert_allclose(vtf.SO3(wxyz).as_matrix(), expected.rotation, atol=1e-6)
    assert np.linalg.norm(scene.link_pose("right_hand_link")[0] - zero_position) > 0.1


def test_prismatic_joint_and_bad_joint_names():
    server = local_server()
    try:
        with pytest.raises(ValueError):
            Scene(server, baxter_urdf(), ["right_hand_joint"], print, print)  # A fixed joint.
        joints = [*JOINTS, "r_gripper_l_finger_joint"]
        scene = Scene(server, baxter_urdf(), joints, print, print)
        q = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.015])
        scene.set_robot(q)
        position, wxyz = scene.link_pose("r_gripper_l_finger")
        expected = pinocchio_pose(q, "r_gripper_l_finger", joints)
        np.testing.assert_allclose(position, expected.translation, atol=1e-6)
        np.testing.assert_allclose(vtf.SO3(wxyz).as_matrix(), expected.rotation, atol=1e-6)
    finally:
        server.stop()


def test_set_robot_input_and_cost(setup):
    _, scene, _ = setup
    with pytest.raises(ValueError):
        scene.set_robot(np.zeros(6))
    with pytest.raises(ValueError):
        scene.link_pose("no_such_link")
    qs = np.random.default_rng(0).uniform(-1.0, 1.0, (300, 7))
    start = time.perf_counter()
    for q in qs:
        scene.set_robot(q)
    assert (time.perf_counter() - start) / len(qs) < 5e-3


def test_obstacles_added_updated_removed(setup):
    _, scene, _ = setup
    scene.set_obstacles(OBSTACLES)
    assert set(scene._obstacles) == {"ball", "table", "pole"}
    gizmos = {k: o.gizmo for k, o in scene._obstacles.items()}
    ball_geometry = scene._server.scene._handle_from_node_name[f"{gizmos['ball'].name}/geometry"]
    np.testing.assert_allclose(gizmos["ball"].position, [0.8, -0.5, 0.1])
    np.testing.assert_allclose(np.abs(gizmos["table"].wxyz), [0.0, 0.0, 0.0, 1.0])
    a, b = capsule_endpoints(gizmos["pole"].position, gizmos["pole"].wxyz, np.linalg.norm([0.1, 0, 0.6]))
    np.testing.assert_allclose(a, [0.6, -0.9, -0.2], atol=1e-9)
    np.testing.assert_allclose(b, [0.7, -0.9, 0.4], atol=1e-9)

    # Re-sending or moving keeps every node; a new radius rebuilds only the geometry.
    moved = [dict(OBSTACLES[0], center=[0.7, -0.4, 0.2]), *OBSTACLES[1:]]
    scene.set_obstacles(moved)
    assert {k: o.gizmo for k, o in scene._obstacles.items()} == gizmos
    np.testing.assert_allclose(gizmos["ball"].position, [0.7, -0.4, 0.2])
    assert scene._server.scene._handle_from_node_name[f"{gizmos['ball'].name}/geometry"] is ball_geometry
    scene.set_obstacles([dict(moved[0], radius=0.2), *moved[1:]])
    assert scene._obstacles["ball"].gizmo is gizmos["ball"]
    assert scene._server.scene._handle_from_node_name[f"{gizmos['ball'].name}/geometry"] is not ball_geometry

    scene.set_obstacles([OBSTACLES[1], {"id": "crate", "shape": "box", "center": [1, 0, 0], "size": [0.2] * 3}])
    assert set(scene._obstacles) == {"table", "crate"}
    assert gizmos["ball"]._impl.removed and gizmos["pole"]._impl.removed
    assert not gizmos["table"]._impl.removed

    with pytest.raises(ValueError):
        scene.set_obstacles([{"id": "x", "shape": "cone"}])
    with pytest.raises(ValueError):
        scene.set_obstacles([OBSTACLES[0], OBSTACLES[0]])
    scene.set_obstacles([])
    assert scene._obstacles == {}


def test_human_faces_gaze(setup):
    _, scene, _ = setup
    scene.set_human(np.array([1.6, -0.2, 0.65]), np.array([-2.0, 0.0, 0.0]))
    human = scene._human
    assert human.visible
    np.testing.assert_allclose(human.position, [1.6, -0.2, 0.65])
    np.testing.assert_allclose(vtf.SO3(human.wxyz) @ np.array([1.0, 0, 0]), [-1.0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(vtf.SO3(human.wxyz) @ np.array([0, 0, 1.0]), [0, 0, 1.0], atol=1e-12)
    scene.set_human(np.array([1.6, -0.2, 0.65]), np.array([0.0, 0.0, -1.0]))
    np.testing.assert_allclose(vtf.SO3(human.wxyz) @ np.array([1.0, 0, 0]), [0, 0, -1.0], atol=1e-12)
    with pytest.raises(ValueError):
        scene.set_human(np.zeros(3), np.zeros(3))


def test_paths_segments_and_goal(setup):
    _, scene, _ = setup
    reference = np.random.default_rng(1).normal(size=(50, 3))
    scene.set_paths(reference, reference[:1])
    assert scene._reference.visible and not scene._trail.visible
    np.testing.assert_allclose(scene._reference.points[:, 0], reference[:-1], atol=1e-6)
    np.testing.assert_allclose(scene._reference.points[:, 1], reference[1:], atol=1e-6)
    scene.set_paths(reference[:0], reference[:10])
    assert not scene._reference.visible and scene._trail.points.shape == (9, 2, 3)
    with pytest.raises(ValueError):
        scene.set_paths(reference[:, :2], reference)

    p = np.zeros(3)
    scene.set_segments((p, np.ones(3)), [], d_s=0.05, d_i=0.3)
    assert scene._gaze_segment.visible and not scene._pairs.visible
    distances = [0.01, 0.05, 0.175, 0.3, 0.5]
    scene.set_segments(None, [(p, p + d, d) for d in distances], d_s=0.05, d_i=0.3)
    assert not scene._gaze_segment.visible and scene._pairs.visible
    assert scene._pairs.points.shape == (5, 2, 3) and scene._pairs.colors.shape == (5, 2, 3)
    colors = scene._pairs.colors[:, 0].astype(int)
    assert colors[0][0] > 200 and colors[0][1] < 60  # Red below d_s ...
    np.testing.assert_array_equal(colors[0], colors[1])  # ... and at it.
    assert colors[2][0] > 200 and colors[2][1] > 180  # Yellow halfway.
    assert colors[3][1] > 150 and colors[3][0] < 60  # Green at d_i ...
    np.testing.assert_array_equal(colors[3], colors[4])  # ... and beyond.
    scene.set_segments(None, [(p, p, 0.1)] * 2, d_s=0.05, d_i=0.3)
    assert scene._pairs.points.shape == (2, 2, 3)
    scene.set_segments(None, [], d_s=0.05, d_i=0.3)
    assert not scene._pairs.visible

    scene.set_goal(np.array([0.7, -0.6, 0.4]), None)
    assert scene._goal.visible
    np.testing.assert_allclose(scene._goal.wxyz, [1.0, 0, 0, 0])
    scene.set_goal(None, None)
    assert not scene._goal.visible


def test_set_calls_fire_no_callbacks_but_drags_do(setup):
    server, scene, recorder = setup
    scene.set_robot(np.ones(7))
    scene.set_obstacles(OBSTACLES)
    scene.set_human(np.array([1.6, -0.2, 0.65]), np.array([-1.0, 0.0, 0.0]))
    scene.set_goal(np.array([0.7, -0.6, 0.4]), np.array([0.0, 1.0, 0.0, 0.0]))
    scene.set_paths(np.zeros((3, 3)), np.zeros((3, 3)))
    scene.set_segments(None, [], 0.05, 0.3)
    wait_for_callbacks(scene)
    assert recorder.calls() == 0

    ball = scene._obstacles["ball"].gizmo
    drag(server, ball.name, "start")
    drag(server, ball.name, "update", position=(1.0, 2.0, 3.0), wxyz=(1.0, 0, 0, 0))
    scene.set_obstacles(OBSTACLES)  # Stale scenario: must not yank the gizmo from the user.
    np.testing.assert_allclose(ball.position, [1.0, 2.0, 3.0])
    drag(server, ball.name, "end")
    wait_for_callbacks(scene)
    assert [c[0] for c in recorder.obstacle] == ["ball", "ball"]
    np.testing.assert_allclose(recorder.obstacle[-1][1], [1.0, 2.0, 3.0])
    scene.set_obstacles(OBSTACLES)
    np.testing.assert_allclose(ball.position, [0.8, -0.5, 0.1])

    wxyz = vtf.SO3.from_z_radians(np.pi / 2).wxyz
    drag(server, scene._human.name, "start")
    drag(server, scene._human.name, "update", position=(1.0, 0.0, 1.5), wxyz=wxyz)
    drag(server, scene._human.name, "end")
    drag(server, scene._goal.name, "start")
    drag(server, scene._goal.name, "update", position=(0.5, 0.5, 0.5), wxyz=wxyz)
    drag(server, scene._goal.name, "end")
    wait_for_callbacks(scene)
    eye, gaze = recorder.human[-1]
    np.testing.assert_allclose(eye, [1.0, 0.0, 1.5])
    np.testing.assert_allclose(gaze, [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(recorder.goal[-1][0], [0.5, 0.5, 0.5])
    np.testing.assert_allclose(recorder.goal[-1][1], wxyz)
    assert len(recorder.obstacle) == 2
