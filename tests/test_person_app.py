"""The whole person in the live app (docs/api.md): bodies through PUT /api/human, the
estimate the controller gets, the stale body as a keep-out volume, speed and separation
monitoring's parameters and readings, a scenario's motion and the Person folder's walk.

The API through the real app (tests/app_server.py); what the controller sees in-process,
from the Period each step gets.
"""

import json
import socket
import time

import numpy as np
import pytest
import viser
import viser.transforms as vtf

from app import person_pose
from app.loop import ControlLoop
from app.session import Session
from app.tuning import Tuner
from app.view import Viewer
from app.view.plots import plotted
from solver import scenario
from solver.person import Body, Motion
from tests.conftest import shipped, wait_for

EYE, GAZE = [1.2, -0.9, 0.6], [-1.0, 0.6, -0.6]
BODY = person_pose.standing_body({"eye": EYE, "gaze": GAZE})
HUMAN = {"eye": EYE, "gaze": GAZE, "body": BODY}


def recording(session: Session) -> list:
    """The Periods the session's controller is given, from now on."""
    periods = []
    step = session.controller.step
    session.controller.step = lambda q, period: periods.append(period) or step(q, period)
    return periods


def shifted(human: dict, offset) -> dict:
    moved = {name: np.add(p, offset).tolist() for name, p in human["body"].items()}
    return {**human, "eye": np.add(human["eye"], offset).tolist(), "body": moved}


# -- PUT /api/human with a body ---------------------------------------------------------------


def loop_separations(client, since: float) -> float:
    """The separation S [m] the live loop's own periods after ``since`` [s] measured (the history
    holds the rows the loop reports): the median of the last ten of twenty, the scene written
    to the loop by then."""

    def rows() -> list[float | None]:
        history = client.get("/api/history", params={"seconds": 1}).json()
        return [d for t, d in zip(history["t"], history["separation"], strict=True) if t > since]

    assert wait_for(lambda: len(rows()) >= 20)
    separations = rows()[-10:]
    assert None not in separations, separations  # every period had the person
    return float(np.median(separations))


def test_a_body_put_shows_in_get_and_in_the_period(client):
    radii = {"torso": 0.2, "forearm": 0.05}
    put = client.put("/api/human", json={**HUMAN, "radii": radii})
    assert put.status_code == 200
    got = client.get("/api/human").json()
    assert got.pop("estimate")["positions"].keys() == BODY.keys()  # a body from the API feeds the estimate
    assert got == {**HUMAN, "radii": radii}
    near = loop_separations(client, since=client.get("/api/state").json()["t"])
    far_body = shifted(HUMAN, [0.5, -0.5, 0.0])  # the whole body half a metre further out, each way
    assert client.put("/api/human", json={**far_body, "radii": radii}).status_code == 200
    far = loop_separations(client, since=client.get("/api/state").json()["t"])
    assert far > near + 0.3, (near, far)  # the loop's periods measure the arm to the body as put
    without = client.put("/api/human", json={"eye": EYE, "gaze": GAZE})  # a whole person: no body now
    assert without.json() == {"eye": EYE, "gaze": GAZE}


BAD_BODIES = [
    ({**HUMAN, "body": {**BODY, "knee_left": [1.0, -0.9, 0.0]}}, "knee_left"),
    ({**HUMAN, "body": {**BODY, "wrist_left": [1.0, -0.9, 150.0]}}, "wrist_left"),  # 150 m up
    ({**HUMAN, "body": {**BODY, "elbow_left": [1.0, -0.9, 60.0]}}, "elbow_left"),  # a 60 m upper arm
    ({**HUMAN, "body": {**BODY, "elbow_right": [1.0, -0.9]}}, "elbow_right"),
    ({**HUMAN, "body": {**BODY, "pelvis": "NaN"}}, "pelvis"),  # sent as [NaN, -0.9, 0.0]
    ({**HUMAN, "body": ["head"]}, "body"),
    ({**HUMAN, "radii": {"torso": -0.1}}, "torso"),
    ({**HUMAN, "radii": {"tail": 0.1}}, "tail"),
]


@pytest.mark.parametrize("body,field", BAD_BODIES, ids=[f for _, f in BAD_BODIES])
def test_bad_bodies_are_rejected_naming_the_field_and_change_nothing(client, body, field):
    client.put("/api/human", json=HUMAN)

    def data() -> dict:  # the person as given (the estimate's prediction moves on with time)
        return {k: v for k, v in client.get("/api/human").json().items() if k != "estimate"}

    before = data()
    text = json.dumps(body).replace('"NaN"', "[NaN, -0.9, 0.0]")
    response = client.put("/api/human", content=text, headers={"content-type": "application/json"})
    assert response.status_code == 422 and field in json.dumps(response.json()["detail"])
    assert data() == before


def test_the_solvers_helpers_name_the_field_for_the_gui_path_too():
    session = Session(scenario.read("s4-gaze"))
    before = session.human_pose()
    for body, radii, field in [
        ({"knee_left": [0, 0, 0]}, None, "human.body"),
        ({"wrist_left": [0, 0, float("nan")]}, None, "human.body.wrist_left"),
        ({"neck": [0, 0, 100.5]}, None, "human.body.neck"),
        (BODY, {"head": -0.1}, "human.radii.head"),
    ]:
        with pytest.raises(scenario.ScenarioError) as error:
            session.set_human(EYE, GAZE, None, body, radii)
        assert error.value.field.startswith(field), error.value.field
        assert session.human_pose() == before


# -- the velocity estimate ----------------------------------------------------------------------


def test_bodies_5_cm_apart_every_tenth_of_a_second_read_half_a_metre_per_second(client):
    client.put("/api/human", json={"eye": EYE, "gaze": GAZE})  # no body: the estimate restarts
    assert client.get("/api/state").json()["human"]["velocity"] is None  # nothing measured
    t0 = time.time() - 1.0
    for k in range(11):  # stamped by the tracker's clock (Unix time): the server's pace does not matter
        put = client.put("/api/human", json={**shifted(HUMAN, [0.05 * k, 0.0, 0.0]), "t": t0 + 0.1 * k})
        assert put.status_code == 200
    velocity = client.get("/api/state").json()["human"]["velocity"]
    assert velocity[0] == pytest.approx(0.5, abs=0.05)
    assert abs(velocity[1]) < 0.05 and abs(velocity[2]) < 0.05


def test_the_controller_gets_the_estimated_velocity_and_the_body():
    session = Session(scenario.read("s4-gaze"))
    periods = recording(session)
    t0 = time.time() - 1.1  # the last 1.1 s, stamped on the tracker's clock (Unix time)
    session.set_human(EYE, GAZE, 1.0, BODY, t=t0)
    session.tick()
    assert not periods[-1].human.body.velocities["pelvis"].any()  # one body: standing, as far as anyone knows
    for k in range(1, 11):
        session.set_human(EYE, GAZE, 1.0, shifted(HUMAN, [0.0, 0.04 * k, 0.0])["body"], t=t0 + 0.1 * k)
    session.tick()
    human = periods[-1].human
    assert human.body.velocities["pelvis"][1] == pytest.approx(0.4, abs=0.05)
    assert abs(human.body.velocities["pelvis"][0]) < 0.05 and abs(human.body.velocities["pelvis"][2]) < 0.05
    assert human.uncertainty > 0
    # where the last body was, 0.1 s ago by its stamp, moved on at 0.4 m/s: the latency is made up for
    ahead = 0.4 * (time.time() - (t0 + 1.0))
    np.testing.assert_allclose(human.body.joints["pelvis"], np.add(BODY["pelvis"], [0.0, 0.4 + ahead, 0.0]), atol=0.02)
    session.set_human(EYE, GAZE, None, BODY, tracked=False)  # placed (a drag): still, where it is put
    session.tick()
    assert periods[-1].human.velocity is None and periods[-1].human.body.velocities is None


# -- stale data: the whole last known body is a keep-out volume --------------------------------


def test_a_stale_body_is_an_obstacle_for_the_controller_and_fresh_data_takes_it_back():
    session = Session(scenario.read("s4-gaze"))
    periods = recording(session)
    session.set_human(EYE, GAZE, 0.05, BODY)
    session.tick()
    assert periods[-1].human is not None and periods[-1].obstacles == []
    assert wait_for(lambda: session.state()["human"]["stale"])  # 50 ms on the clock, however late
    session.tick()
    assert periods[-1].human is None  # the gaze term is off
    figure = Body.from_dict(BODY).capsules()
    parts = {o.id: o for o in periods[-1].obstacles}
    assert set(parts) == {f"person.{name}" for name in figure.names}  # every part, not the head alone
    for name, (a, b), radius in zip(figure.names, figure.ends, figure.radius, strict=True):
        obstacle = parts[f"person.{name}"]
        np.testing.assert_allclose([obstacle.a, obstacle.b], [a, b])
        assert obstacle.radius == radius and not obstacle.velocity.any() and not obstacle.sweep.any()
    status = session.state()["human"]
    assert status["stale"] and {o["id"] for o in status["obstacles"]} == set(parts)
    assert session.snapshot().human_stale
    session.set_human(EYE, GAZE, 0.05, BODY)
    session.tick()
    assert periods[-1].human is not None and periods[-1].obstacles == []


def test_a_stale_body_is_measured_by_the_api(client):
    client.post("/api/scenario", json={"name": "s1-vertical"})  # no obstacles of its own
    assert client.put("/api/human", json={**HUMAN, "timeout": 0.2}).status_code == 200

    def stale() -> bool:  # the flag turns with the clock, the metrics with the next period read
        state = client.get("/api/state").json()
        # the person is an obstacle now, not monitored; the arm is measured to the body
        return (
            state["human"]["stale"]
            and state["metrics"]["separation"] is None
            and (state["metrics"]["min_obstacle_distance"] is not None)
        )

    assert wait_for(stale)
    state = client.get("/api/state").json()
    assert state["human"]["stale"] and len(state["human"]["obstacles"]) == 9
    assert client.get("/api/obstacles").json() == []  # not one of the user's obstacles
    # The compiled loop's own periods keep their distance to it: the history holds the rows the
    # loop reports (the state's metrics are measured again in Python from its q).
    assert client.get("/api/health").json()["loop"] == "compiled"
    since = state["t"]

    def rows() -> list[float | None]:
        history = client.get("/api/history", params={"seconds": 1}).json()
        return [d for t, d in zip(history["t"], history["min_obstacle_distance"], strict=True) if t > since]

    # The periods it ran before the next housekeeping wrote it the scene may not have the body;
    # from then on, every period measures the arm to it.
    assert wait_for(lambda: len([d for d in rows() if d is not None]) >= 10), rows()
    distances = rows()
    distances = distances[next(k for k, d in enumerate(distances) if d is not None) :]
    assert None not in distances, distances
    d_s = client.get("/api/params").json()["collision"]["d_s"]
    assert min(distances) >= d_s - 1e-6
    last = client.get("/api/state").json()
    assert rows()[-1] == pytest.approx(last["metrics"]["min_obstacle_distance"], abs=0.02)  # that body's
    client.put("/api/human", json=HUMAN)


def test_the_person_ids_are_reserved(client):
    response = client.post(
        "/api/obstacles", json={"id": "person.torso", "shape": "sphere", "center": [1, 0, 0], "radius": 0.1}
    )
    assert response.status_code == 422 and "reserved" in response.text


# -- speed and separation monitoring in the API -----------------------------------------------


def test_ssm_parameters_are_in_get_and_patch_params(client):
    params = client.get("/api/params").json()
    assert params["ssm"]["enabled"] is False and params["ssm"]["human_speed"] == 1.6
    patched = client.patch("/api/params", json={"ssm": {"reaction_time": 0.2}})
    assert patched.status_code == 200 and patched.json()["ssm"]["reaction_time"] == 0.2
    bad = client.patch("/api/params", json={"ssm": {"deceleration": 0}})
    assert bad.status_code == 422 and "deceleration" in bad.text
    assert client.get("/api/params").json()["ssm"]["reaction_time"] == 0.2
    client.patch("/api/params", json={"ssm": params["ssm"]})


def test_the_state_reports_separation_protective_distance_speed_scale_and_view_angle(client):
    client.post("/api/scenario", json={"name": "s1-vertical"})
    client.put("/api/human", json=HUMAN)
    assert wait_for(lambda: client.get("/api/state").json()["metrics"]["separation"] is not None)
    off = client.get("/api/state").json()["metrics"]
    assert off["separation"] > 0 and off["protective_distance"] is None  # measured, not monitored
    assert 0 <= off["view_angle"] <= 180 and off["speed_scale"] == 1.0
    client.patch("/api/params", json={"ssm": {"enabled": True}})
    assert wait_for(lambda: client.get("/api/state").json()["metrics"]["protective_distance"] is not None)
    on = client.get("/api/state").json()["metrics"]
    assert on["separation"] > 0 and on["protective_distance"] >= 0.05  # at least Z
    assert 0 <= on["speed_scale"] <= 1
    history = client.get("/api/history", params={"seconds": 1}).json()
    assert history["separation"][-1] is not None and history["speed_scale"][-1] is not None
    client.patch("/api/params", json={"ssm": {"enabled": False}})


# -- a scenario's motion and the walk -----------------------------------------------------------


def test_a_scenario_motion_plays_on_the_sessions_clock_and_loops_with_the_trajectory():
    data = shipped("s5-coworker")
    session = Session(scenario.validate(data))
    start = session.human_pose()
    assert start["body"] == data["human"]["body"]
    motion = Motion(tuple(data["human"]["motion"]))
    first = data["human"]["motion"][0]
    mid = 0.5 * (first["from"] + first["to"])

    def at(t: float) -> None:  # the person where the motion has them t [s] into the leg
        np.testing.assert_allclose(np.subtract(session.human_pose()["eye"], start["eye"]), motion.offset(t), atol=0.01)
        for name, p in start["body"].items():
            np.testing.assert_allclose(np.subtract(session.human_pose()["body"][name], p), motion.offset(t), atol=0.01)

    while session.sim_time < mid:  # the person walks on the session's clock, whatever the arm's pace
        session.tick()
    at(session.sim_time)
    assert session.state()["human"]["velocity"] == first["velocity"]  # the motion's: measured
    while session.leg_time < session.trajectory.duration - 1e-9:  # the rest of the leg, however slowed
        session.tick()
    leg = session.sim_time
    at(leg)  # where the motion left them
    assert np.linalg.norm(motion.offset(leg)) > 0.01
    session.tick()  # the next leg starts: so does the motion, from the scenario's start
    at(0.0)
    while session.sim_time < leg + mid:
        session.tick()
    at(session.sim_time - leg)


def test_the_walk_goes_up_to_the_hand_stops_and_comes_back():
    session = Session(scenario.read("s4-gaze"))
    session.set_body(True)
    start = session.human_pose()
    hand = np.array(session.state()["ee"]["position"])

    def gap() -> float:
        return float(np.linalg.norm((person_pose.root(session.human_pose()) - hand)[:2]))

    far = gap()  # to the hand where it was when the walk started
    session.walk_toward_robot()
    gaps = []
    while session.state()["human"]["walking"]:
        session.tick()
        gaps.append(gap())
    assert far > person_pose.WALK_STOP + 0.3 and min(gaps) == pytest.approx(person_pose.WALK_STOP, abs=0.01)
    standing = sum(abs(g - min(gaps)) < 1e-9 for g in gaps) * session.dt
    assert standing == pytest.approx(person_pose.WALK_PAUSE, abs=0.05)
    back = session.human_pose()  # where it started
    np.testing.assert_allclose(back["eye"], start["eye"], atol=1e-9)
    for name, p in start["body"].items():
        np.testing.assert_allclose(back["body"][name], p, atol=1e-9)
    assert session.state()["human"]["velocity"] is None  # the walk over, nothing is measured


def test_the_walk_is_refused_at_the_arm():
    session = Session(scenario.read("s4-gaze"))
    hand = session.state()["ee"]["position"]
    session.set_human(np.add(hand, [0.2, 0.0, 0.6]).tolist(), GAZE)
    with pytest.raises(scenario.ScenarioError):
        session.walk_toward_robot()
    assert not session.state()["human"]["walking"]


# -- the person gizmo's move -----------------------------------------------------------------


def test_the_person_gizmo_moves_and_turns_the_whole_person_rigidly_about_the_vertical():
    pose = {**HUMAN, "radii": {"torso": 0.2}}
    position, wxyz = person_pose.frame(pose)
    np.testing.assert_allclose(position, BODY["pelvis"])
    heading = (vtf.SO3.from_z_radians(np.pi / 2) @ vtf.SO3(wxyz)).wxyz  # turned by +90° about z
    turned = person_pose.moved(pose, position + [0.5, 0.0, 0.0], heading)
    assert turned["radii"] == pose["radii"]
    np.testing.assert_allclose(turned["body"]["pelvis"], np.add(BODY["pelvis"], [0.5, 0.0, 0.0]), atol=1e-12)
    for name, p in BODY.items():  # every joint keeps its distance to the pelvis and its height
        before, after = np.subtract(p, BODY["pelvis"]), np.subtract(turned["body"][name], turned["body"]["pelvis"])
        np.testing.assert_allclose(after, [-before[1], before[0], before[2]], atol=1e-12)
    np.testing.assert_allclose(turned["gaze"], [-GAZE[1], GAZE[0], GAZE[2]], atol=1e-12)
    np.testing.assert_allclose(
        vtf.SO3(person_pose.frame(turned)[1]).as_matrix(), vtf.SO3(heading).as_matrix(), atol=1e-12
    )
    tilted = person_pose.moved(pose, position, np.array([np.cos(0.3), np.sin(0.3), 0.0, 0.0]))  # a roll: ignored
    np.testing.assert_allclose(tilted["body"]["head"], BODY["head"], atol=1e-12)


def test_the_plots_are_sent_no_nan_where_some_line_has_a_value():
    """uPlot cannot scale an axis over NaN (S_p without monitoring), and a plot given a new axis
    stops following its data: a missing S_p is drawn at 0 beside S, times without any value are
    left out, and a plot with no value at all keeps its times (blank)."""
    t = np.array([0.0, 0.01, 0.02, 0.03])
    s = [0.62, np.nan, 0.66, 0.64]
    sent = plotted(t, np.array([s, [0.21, np.nan, np.nan, 0.23]]))
    np.testing.assert_array_equal(sent[0], [0.0, 0.02, 0.03])
    np.testing.assert_array_equal(sent[1], [0.62, 0.66, 0.64])
    np.testing.assert_array_equal(sent[2], [0.21, 0.0, 0.23])
    blank = plotted(t, np.full((1, 4), np.nan))
    np.testing.assert_array_equal(blank[0], t)
    assert np.isnan(blank[1]).all()


def test_the_pages_person_and_head_gizmos_move_the_whole_person_and_turn_the_gaze():
    """The viewer's drag callbacks (the browser test drags the person's gizmo with the mouse)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    try:
        session = Session(scenario.read("s4-gaze"))
        viewer = Viewer(server, session, ControlLoop(session), Tuner(session))
        session.set_human(EYE, GAZE, None, BODY, {"torso": 0.2})
        position, wxyz = person_pose.frame(session.human_pose())
        viewer._person_moved(position + [0.0, 0.3, 0.0], wxyz)  # slid 30 cm to the left
        moved = session.human_pose()
        np.testing.assert_allclose(moved["eye"], np.add(EYE, [0.0, 0.3, 0.0]), atol=1e-12)
        for name, p in BODY.items():
            np.testing.assert_allclose(moved["body"][name], np.add(p, [0.0, 0.3, 0.0]), atol=1e-12)
        np.testing.assert_allclose(moved["gaze"], GAZE, atol=1e-12)
        viewer._gaze_turned(np.array([0.0, 0.0, -1.0]))  # looking down: the body stays
        turned = session.human_pose()
        assert turned["gaze"] == [0.0, 0.0, -1.0] and turned["body"] == moved["body"] and turned["eye"] == moved["eye"]
        assert turned["radii"] == {"torso": 0.2} and "timeout" not in turned  # the page's person never goes stale
    finally:
        server.stop()
