"""Tests of the Viser scene (app/view/) on a local server with Baxter's right arm."""

from __future__ import annotations

import asyncio
import socket

import numpy as np
import pinocchio as pin
import pytest
import viser
import viser.transforms as vtf
from viser import _messages

from app.person_pose import frame, standing_body
from app.view.obstacles import capsule_endpoints
from app.view.robot import RobotView
from app.view.scene import Scene
from solver.person import PARTS, RADII, Body
from solver.robot import RobotModel
from solver.robots import load_robot, share_folder

BAXTER = load_robot("baxter_right")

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
        self.person: list[tuple] = []
        self.gaze: list[tuple] = []
        self.goal: list[tuple] = []

    def calls(self) -> int:
        return len(self.obstacle) + len(self.person) + len(self.gaze) + len(self.goal)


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
        BAXTER,
        on_obstacle_moved=lambda *args: recorder.obstacle.append(args),
        on_person_moved=lambda *args: recorder.person.append(args),
        on_gaze_turned=lambda *args: recorder.gaze.append(args),
        on_goal_moved=lambda *args: recorder.goal.append(args),
    )
    yield server, scene, recorder
    server.stop()


def wait_for_callbacks(scene: Scene) -> None:
    """Returns once the drag callbacks queued so far have run."""
    scene.gizmos.callbacks.submit(lambda: None).result(timeout=5)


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
    """The frame's world pose from the whole URDF's model, every other joint at zero."""
    model = pin.buildModelFromUrdf(str(BAXTER.urdf_path))
    data = model.createData()
    q_pin = pin.neutral(model)
    for name, value in zip(joints, q, strict=True):
        q_pin[model.joints[model.getJointId(name)].idx_q] = value
    pin.framesForwardKinematics(model, data, q_pin)
    return data.oMf[model.getFrameId(frame)]


def shown_pose(server: viser.ViserServer, link: str) -> tuple[np.ndarray, np.ndarray]:
    """A link's world pose as the scene shows it, its node's and every parent node's poses composed."""
    nodes = server.scene._handle_from_node_name
    (name,) = [n for n in nodes if n.startswith("/robot/") and n.rsplit("/", 1)[1] == link]
    pose = vtf.SE3.identity()
    parts = name.split("/")
    for k in range(2, len(parts) + 1):
        node = nodes["/".join(parts[:k])]
        pose = pose @ vtf.SE3.from_rotation_and_translation(vtf.SO3(node.wxyz), node.position)
    return pose.translation(), pose.rotation().wxyz


def test_the_robot_is_shown_where_pinocchio_places_its_links(setup):
    server, scene, _ = setup
    scene.robot.show(np.zeros(7))
    zero_position, _ = shown_pose(server, "right_hand_link")
    q = np.array([0.4, -0.6, 0.8, 1.1, -0.7, 0.9, 1.3])
    scene.robot.show(q)
    for link in ("right_hand_link", "right_gripper", "left_hand_link"):
        position, wxyz = shown_pose(server, link)
        expected = pinocchio_pose(q, link)
        np.testing.assert_allclose(position, expected.translation, atol=1e-6)
        np.testing.assert_allclose(vtf.SO3(wxyz).as_matrix(), expected.rotation, atol=1e-6)
    assert np.linalg.norm(shown_pose(server, "right_hand_link")[0] - zero_position) > 0.1


def test_a_prismatic_joint_shifts_its_link():
    joints = [*JOINTS, "r_gripper_l_finger_joint"]
    robot = RobotModel("baxter_right_finger", BAXTER.urdf_path, [share_folder()], joints, ["right_gripper"])
    server = local_server()
    try:
        view = RobotView(server, robot)
        q = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.015])
        view.show(q)
        position, wxyz = shown_pose(server, "r_gripper_l_finger")
        expected = pinocchio_pose(q, "r_gripper_l_finger", joints)
        np.testing.assert_allclose(position, expected.translation, atol=1e-6)
        np.testing.assert_allclose(vtf.SO3(wxyz).as_matrix(), expected.rotation, atol=1e-6)
    finally:
        server.stop()


def test_the_robot_takes_its_configuration_and_sends_one_pose_per_moved_joint(setup, monkeypatch):
    server, scene, _ = setup
    with pytest.raises(ValueError):
        scene.robot.show(np.zeros(6))
    # The cost counted in what is sent, not in wall time: one pose message per moved joint, nothing else
    # (no mesh or node sent again), however many updates.
    sent = []
    queue = server.scene._queue_scene_message
    monkeypatch.setattr(server.scene, "_queue_scene_message", lambda message: sent.append(message) or queue(message))
    qs = np.random.default_rng(0).uniform(-1.0, 1.0, (300, 7))
    for q in qs:
        scene.robot.show(q)
    assert len(sent) == len(qs) * len(JOINTS)
    assert {type(m) for m in sent} == {_messages.SetOrientationMessage}  # revolute joints turn their frame only


def test_obstacles_added_updated_removed(setup):
    server, scene, _ = setup
    scene.obstacles.show(OBSTACLES)
    assert set(scene.obstacles.shown) == {"ball", "table", "pole"}
    gizmos = {k: o.gizmo for k, o in scene.obstacles.shown.items()}
    ball_geometry = server.scene._handle_from_node_name[f"{gizmos['ball'].name}/geometry"]
    np.testing.assert_allclose(gizmos["ball"].position, [0.8, -0.5, 0.1])
    np.testing.assert_allclose(np.abs(gizmos["table"].wxyz), [0.0, 0.0, 0.0, 1.0])
    a, b = capsule_endpoints(gizmos["pole"].position, gizmos["pole"].wxyz, np.linalg.norm([0.1, 0, 0.6]))
    np.testing.assert_allclose(a, [0.6, -0.9, -0.2], atol=1e-9)
    np.testing.assert_allclose(b, [0.7, -0.9, 0.4], atol=1e-9)

    # Re-sending or moving keeps every node; a new radius rebuilds only the geometry.
    moved = [dict(OBSTACLES[0], center=[0.7, -0.4, 0.2]), *OBSTACLES[1:]]
    scene.obstacles.show(moved)
    assert {k: o.gizmo for k, o in scene.obstacles.shown.items()} == gizmos
    np.testing.assert_allclose(gizmos["ball"].position, [0.7, -0.4, 0.2])
    assert server.scene._handle_from_node_name[f"{gizmos['ball'].name}/geometry"] is ball_geometry
    scene.obstacles.show([dict(moved[0], radius=0.2), *moved[1:]])
    assert scene.obstacles.shown["ball"].gizmo is gizmos["ball"]
    assert server.scene._handle_from_node_name[f"{gizmos['ball'].name}/geometry"] is not ball_geometry

    scene.obstacles.show([OBSTACLES[1], {"id": "crate", "shape": "box", "center": [1, 0, 0], "size": [0.2] * 3}])
    assert set(scene.obstacles.shown) == {"table", "crate"}
    assert gizmos["ball"]._impl.removed and gizmos["pole"]._impl.removed
    assert not gizmos["table"]._impl.removed

    with pytest.raises(ValueError):
        scene.obstacles.show([{"id": "x", "shape": "cone"}])
    with pytest.raises(ValueError):
        scene.obstacles.show([OBSTACLES[0], OBSTACLES[0]])
    scene.obstacles.show([])
    assert scene.obstacles.shown == {}


EYE = np.array([1.6, -0.2, 0.65])
BODY = standing_body({"eye": EYE.tolist(), "gaze": [-1.0, 0.0, 0.0]})


def show_person(scene: Scene, body: dict = BODY, eye=EYE, gaze=(-2.0, 0.0, 0.0), stale: bool = False) -> None:
    pose = {"eye": list(eye), "gaze": list(gaze), "body": body}
    scene.human.show(frame(pose), np.asarray(eye), np.asarray(gaze), Body.from_dict(body).capsules(), stale)


def test_person_is_drawn_as_its_capsules_with_a_face_looking_along_the_gaze(setup):
    _, scene, _ = setup
    show_person(scene)
    head, person = scene.human.head, scene.human.gizmo
    assert head.visible and person.visible
    np.testing.assert_allclose(head.position, EYE)
    np.testing.assert_allclose(vtf.SO3(head.wxyz) @ np.array([1.0, 0, 0]), [-1.0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(vtf.SO3(head.wxyz) @ np.array([0, 0, 1.0]), [0, 0, 1.0], atol=1e-12)
    np.testing.assert_allclose(person.position, BODY["pelvis"])  # the whole person's gizmo
    # Every part: spheres of its radius at both ends, a cylinder of that radius between them.
    parts = Body.from_dict(BODY).capsules()
    spheres = scene.human.spheres.batched_positions.reshape(-1, 2, 3)
    for i, name in enumerate(p[0] for p in PARTS):
        k = parts.names.index(name)
        np.testing.assert_allclose(spheres[i], parts.ends[k], atol=1e-6)
        np.testing.assert_allclose(scene.human.spheres.batched_scales[2 * i : 2 * i + 2], parts.radius[k], atol=1e-6)
        axis = parts.ends[k, 1] - parts.ends[k, 0]
        limb = scene.human.limbs.batched_scales[i]
        np.testing.assert_allclose(limb, [parts.radius[k], parts.radius[k], np.linalg.norm(axis)], atol=1e-6)
        if np.linalg.norm(axis) > 0:
            along = vtf.SO3(scene.human.limbs.batched_wxyzs[i]) @ np.array([0, 0, 1.0])
            np.testing.assert_allclose(along, axis / np.linalg.norm(axis), atol=1e-6)
    # The face sits on the head's sphere where the gaze leaves it.
    face = EYE + np.array([-1.0, 0, 0]) * scene.human.face.position[0]
    assert np.linalg.norm(face - BODY["head"]) == pytest.approx(RADII["head"], abs=1e-9)
    show_person(scene, stale=True)  # the keep-out volume: another colour
    stale_color = scene.human.spheres.batched_colors[0].copy()
    show_person(scene)
    assert not np.array_equal(scene.human.spheres.batched_colors[0], stale_color)
    show_person(scene, gaze=(0.0, 0.0, -1.0))
    np.testing.assert_allclose(vtf.SO3(head.wxyz) @ np.array([1.0, 0, 0]), [0, 0, -1.0], atol=1e-12)
    show_person(scene, body={"neck": BODY["neck"]})  # a part whose joints are not all known is not drawn
    assert not scene.human.limbs.batched_scales[1:].any()
    with pytest.raises(ValueError):
        show_person(scene, gaze=(0.0, 0.0, 0.0))


def test_the_view_cone_opens_at_its_half_angle_around_the_gaze(setup):
    _, scene, _ = setup
    scene.human.show_view_cone(20.0)
    vertices = scene.human.cone.vertices
    np.testing.assert_allclose(vertices[0], 0.0)  # the apex at the eyes
    angles = np.degrees(np.arctan2(np.linalg.norm(vertices[1:, 1:], axis=1), vertices[1:, 0]))
    np.testing.assert_allclose(angles, 20.0, atol=1e-4)  # around the head's +x: the gaze
    assert scene.human.cone.visible
    scene.human.show_view_cone(None)
    assert not scene.human.cone.visible


def test_a_walking_person_is_cheap_to_draw(setup, monkeypatch):
    server, scene, _ = setup
    show_person(scene)
    # The cost counted in what is sent: a person walking (a translation) moves its parts' and gizmos'
    # places only, no mesh or node sent again, however many updates; a person standing sends nothing.
    sent = []
    queue = server.scene._queue_scene_message
    monkeypatch.setattr(server.scene, "_queue_scene_message", lambda message: sent.append(message) or queue(message))
    steps = np.linspace(0.0, 1.0, 101)[1:]
    for x in steps:
        moved = {name: np.add(p, [x, 0.0, 0.0]).tolist() for name, p in BODY.items()}
        show_person(scene, body=moved, eye=EYE + [x, 0.0, 0.0])
    updates = [m for m in sent if isinstance(m, _messages.SceneNodeUpdateMessage)]
    moves = [m for m in sent if isinstance(m, _messages.SetPositionMessage)]
    assert len(updates) + len(moves) == len(sent)  # nothing added, removed, turned or recoloured
    assert {(m.name, *m.updates) for m in updates} == {
        ("/person_body/joints", "batched_positions"),
        ("/person_body/limbs", "batched_positions"),
    }
    assert len(updates) == 2 * len(steps) and {m.name for m in moves} <= {"/person", "/human", "/human/face"}
    assert len(moves) <= 3 * len(steps)
    sent.clear()
    show_person(scene, body=moved, eye=EYE + [1.0, 0.0, 0.0])
    assert sent == []


def test_paths_segments_and_goal(setup):
    _, scene, _ = setup
    reference = np.random.default_rng(1).normal(size=(50, 3))
    scene.overlays.show_paths(reference, reference[:1])
    assert scene.overlays.reference.visible and not scene.overlays.trail.visible
    np.testing.assert_allclose(scene.overlays.reference.points[:, 0], reference[:-1], atol=1e-6)
    np.testing.assert_allclose(scene.overlays.reference.points[:, 1], reference[1:], atol=1e-6)
    scene.overlays.show_paths(reference[:0], reference[:10])
    assert not scene.overlays.reference.visible and scene.overlays.trail.points.shape == (9, 2, 3)
    with pytest.raises(ValueError):
        scene.overlays.show_paths(reference[:, :2], reference)

    p = np.zeros(3)
    scene.overlays.show_segments((p, np.ones(3)), [], d_s=0.05, d_i=0.3)
    assert scene.overlays.gaze_segment.visible and not scene.overlays.pairs.visible
    distances = [0.01, 0.05, 0.175, 0.3, 0.5]
    scene.overlays.show_segments(None, [(p, p + d, d) for d in distances], d_s=0.05, d_i=0.3)
    assert not scene.overlays.gaze_segment.visible and scene.overlays.pairs.visible
    assert scene.overlays.pairs.points.shape == (5, 2, 3) and scene.overlays.pairs.colors.shape == (5, 2, 3)
    colors = scene.overlays.pairs.colors[:, 0].astype(int)
    assert colors[0][0] > 200 and colors[0][1] < 60  # Red below d_s ...
    np.testing.assert_array_equal(colors[0], colors[1])  # ... and at it.
    assert colors[2][0] > 200 and colors[2][1] > 180  # Yellow halfway.
    assert colors[3][1] > 150 and colors[3][0] < 60  # Green at d_i ...
    np.testing.assert_array_equal(colors[3], colors[4])  # ... and beyond.
    scene.overlays.show_segments(None, [(p, p, 0.1)] * 2, d_s=0.05, d_i=0.3)
    assert scene.overlays.pairs.points.shape == (2, 2, 3)
    scene.overlays.show_segments(None, [], d_s=0.05, d_i=0.3)
    assert not scene.overlays.pairs.visible

    # The closest robot-person pair: red at or inside S_p, green from 2·S_p, labelled with both.
    for separation, red in ((0.2, True), (0.5, False)):
        scene.overlays.show_segments(None, [], 0.05, 0.3, person_pair=(p, p + 1.0, separation, 0.21))
        assert scene.overlays.person_pair.visible and scene.overlays.separation_label.visible
        color = scene.overlays.person_pair.colors[0, 0].astype(int)
        assert (color[0] > 200 and color[1] < 60) if red else (color[1] > 150 and color[0] < 60)
        assert scene.overlays.separation_label.text == f"S {separation:.2f} m · S_p 0.21 m"
        np.testing.assert_allclose(scene.overlays.separation_label.position, p + 0.5)
    scene.overlays.show_segments(None, [], 0.05, 0.3, person_pair=None)
    assert not scene.overlays.person_pair.visible and not scene.overlays.separation_label.visible

    scene.overlays.show_goal(np.array([0.7, -0.6, 0.4]), None)
    assert scene.overlays.goal.visible
    np.testing.assert_allclose(scene.overlays.goal.wxyz, [1.0, 0, 0, 0])
    scene.overlays.show_goal(None, None)
    assert not scene.overlays.goal.visible


def test_set_calls_fire_no_callbacks_but_drags_do(setup):
    server, scene, recorder = setup
    scene.robot.show(np.ones(7))
    scene.obstacles.show(OBSTACLES)
    show_person(scene)
    scene.overlays.show_goal(np.array([0.7, -0.6, 0.4]), np.array([0.0, 1.0, 0.0, 0.0]))
    scene.overlays.show_paths(np.zeros((3, 3)), np.zeros((3, 3)))
    scene.overlays.show_segments(None, [], 0.05, 0.3)
    wait_for_callbacks(scene)
    assert recorder.calls() == 0

    ball = scene.obstacles.shown["ball"].gizmo
    drag(server, ball.name, "start")
    drag(server, ball.name, "update", position=(1.0, 2.0, 3.0), wxyz=(1.0, 0, 0, 0))
    scene.obstacles.show(OBSTACLES)  # Stale scenario: must not yank the gizmo from the user.
    np.testing.assert_allclose(ball.position, [1.0, 2.0, 3.0])
    drag(server, ball.name, "end")
    wait_for_callbacks(scene)
    assert [c[0] for c in recorder.obstacle] == ["ball", "ball"]
    np.testing.assert_allclose(recorder.obstacle[-1][1], [1.0, 2.0, 3.0])
    scene.obstacles.show(OBSTACLES)
    np.testing.assert_allclose(ball.position, [0.8, -0.5, 0.1])

    wxyz = vtf.SO3.from_z_radians(np.pi / 2).wxyz
    drag(server, scene.human.gizmo.name, "start")
    drag(server, scene.human.gizmo.name, "update", position=(1.0, 0.0, -0.1), wxyz=wxyz)
    show_person(scene)  # the session has not moved yet: the gizmo stays where the user holds it
    np.testing.assert_allclose(scene.human.gizmo.position, [1.0, 0.0, -0.1])
    drag(server, scene.human.gizmo.name, "end")
    drag(server, scene.human.head.name, "start")
    drag(server, scene.human.head.name, "update", position=tuple(EYE), wxyz=wxyz)
    drag(server, scene.human.head.name, "end")
    drag(server, scene.overlays.goal.name, "start")
    drag(server, scene.overlays.goal.name, "update", position=(0.5, 0.5, 0.5), wxyz=wxyz)
    drag(server, scene.overlays.goal.name, "end")
    wait_for_callbacks(scene)
    position, turn = recorder.person[-1]
    np.testing.assert_allclose(position, [1.0, 0.0, -0.1])
    np.testing.assert_allclose(turn, wxyz)
    (gaze,) = recorder.gaze[-1]
    np.testing.assert_allclose(gaze, [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(recorder.goal[-1][0], [0.5, 0.5, 0.5])
    np.testing.assert_allclose(recorder.goal[-1][1], wxyz)
    assert len(recorder.obstacle) == 2
