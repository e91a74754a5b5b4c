"""The live session on the simulated arm (docs/method.md §15; docs/api.md, ``--plant`` and ``PUT /api/plant``)."""

import asyncio
import socket

import httpx
import numpy as np
import pinocchio as pin
import pytest
import viser

from app.api import create_api
from app.loop import ControlLoop
from app.session import Session
from app.session.views import GHOST_SHOWN
from app.tuning import Tuner
from app.view.viewer import Viewer
from solver import compiled, scenario
from solver.controller import FALLBACK_STATUSES
from solver.errors import ScenarioError
from solver.plant import PART_FORCE_LIMIT
from tests.conftest import shipped
from tests.test_plant import _capsule, smallest_distance


def api(session: Session):
    """A request to the API of ``session`` (in process, its loop not started)."""
    transport = httpx.ASGITransport(create_api(session, ControlLoop(session)))

    def request(method: str, path: str, **kwargs) -> httpx.Response:
        async def send() -> httpx.Response:
            async with httpx.AsyncClient(transport=transport, base_url="http://127.0.0.1") as client:
                return await client.request(method, path, **kwargs)

        return asyncio.run(send())

    return request


def test_the_commands_drive_the_simulated_arm_which_lags_them_and_reaches_the_path():
    session = Session(scenario.read("s1-vertical"), plant="mujoco")
    assert session.plant is not None  # tick() is the Python loop's period: it steps solver/plant.py
    model = session.robot.model
    lags = []
    for _ in range(150):
        session.tick()
        q = session.q
        assert np.isfinite(q).all()
        assert (q >= model.lowerPositionLimit - 1e-6).all() and (q <= model.upperPositionLimit + 1e-6).all()
        assert np.array_equal(q, session.plant.q)  # what is drawn and measured are the simulated joints
        lags.append(np.abs(session.q_command - q).max())
    # A real plant: the arm lags the integrated command while it moves (a perfect one would not),
    # by less than a degree, and the hand stays on the path (independent forward kinematics).
    assert 1e-5 < max(lags) < np.radians(1.0)
    data = model.createData()
    pin.framesForwardKinematics(model, data, session.q)
    hand = data.oMf[model.getFrameId(session.robot.ee_frames[0])].translation
    reference = np.array(session.state()["reference"]["position"])
    assert np.linalg.norm(hand - reference) < 0.005
    state = session.state()["plant"]
    assert state["kind"] == "mujoco" and len(state["q_command"]) == model.nv
    assert state["contact_force"] == 0.0 and state["contact_with"] is None


def test_a_box_added_in_the_hands_way_is_touched_when_avoidance_is_off():
    """A box added live is in the simulation (it is rebuilt), and the contact is measured."""
    session = Session(scenario.read("s1-vertical"), plant="mujoco")
    session.patch_params({"collision": {"enabled": False}})
    for _ in range(5):
        session.tick()
    hand = np.array(session.state()["ee"]["position"])
    built = session.plant
    crate = {"id": "crate", "shape": "box", "center": (hand + [0, 0, 0.12]).tolist(), "size": [0.3, 0.3, 0.1]}
    session.add_obstacle(crate)
    forces = []
    for _ in range(100):
        session.tick()
        forces.append(session.state()["plant"]["contact_force"])
    assert session.plant is not built
    assert max(forces) > 1.0
    assert session.state()["plant"]["contact_with"] in ("crate", None)
    touched = [f for f in forces if f > 0]
    assert touched and session.contact.touched in ("crate", None)


def test_an_obstacle_moved_live_moves_in_the_simulation_without_a_rebuild():
    session = Session(scenario.read("s3-obstacle-elbow"), plant="mujoco")
    session.tick()
    built = session.plant
    spec = session.obstacle_list()[0]
    moved = {**spec, "center": (np.array(spec["center"]) + [0.0, 0.0, 0.3]).tolist()}
    session.update_obstacle(spec["id"], moved)
    session.tick()
    assert session.plant is built
    body = built.obstacle_bodies[spec["id"]]
    np.testing.assert_allclose(built.data.mocap_pos[body], moved["center"], atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("loop", ["python", "compiled"])
def test_a_person_who_walks_into_the_stopped_simulated_arm_is_the_only_contact(loop):
    """s5-coworker live on the plant, the coworker walking up to the hand and into it: while the
    arm moves it keeps d_s from them (coal's distances on the simulated joints), never falls back;
    it is in its protective stop before they come inside d_s, and the contact they then make
    with it is measured, on their body, against ISO/TS 15066's limit for the part. In the Python
    loop (solver/plant.py) and in the compiled one (the core's plant, the body moved in it)."""
    session = Session(scenario.read("s5-coworker"), plant="mujoco")
    session.walk_toward_robot()
    if loop == "compiled":
        session.attach(compiled.live_loop(session.robot, session.dt, 0.0))
    d_s = session.controller.terms["collision"].values["d_s"]
    contacts = []
    for _ in range(300):
        if loop == "compiled":
            session.live.run_periods(1)
            session.housekeep()
        else:
            session.tick()
        assert session.last.status not in FALLBACK_STATUSES
        parts = session.plant_parts
        person = [_capsule(a, b, r) for (a, b), r in zip(parts.ends, parts.radius)]
        if smallest_distance(session.robot, session.q, person) < d_s - 0.005 or session.contact.force > 0:
            assert session.last.status == "protective_stop"
        if session.contact.force > 0:
            contacts.append(session.plant_state())
    assert contacts and all(c["contact_with"].startswith("person.") for c in contacts)
    part = contacts[-1]["contact_with"].removeprefix("person.")
    assert contacts[-1]["contact_limit"] == PART_FORCE_LIMIT[part]
    assert contacts[-1]["contact_limit_exceeded"] == (contacts[-1]["contact_force"] > PART_FORCE_LIMIT[part])


def test_switching_the_plant_keeps_the_arm_where_it_is_and_rejects_another_kind():
    session = Session(scenario.read("s1-vertical"))
    for _ in range(20):
        session.tick()
    q = session.q.copy()
    with pytest.raises(ScenarioError, match="kind"):
        session.set_plant("gazebo")
    assert session.plant is None and session.plant_state() == {"kind": "kinematic"}
    session.set_plant("mujoco")
    np.testing.assert_array_equal(session.plant.q, q)
    session.tick()
    assert session.plant_state()["kind"] == "mujoco"
    session.set_plant("kinematic")
    assert session.plant is None and session.compiled_covers()


def test_the_api_switches_the_plant_and_rejects_a_bad_kind_naming_it():
    session = Session(scenario.read("s1-vertical"))
    request = api(session)
    bad = request("PUT", "/api/plant", json={"kind": "gazebo"})
    assert bad.status_code == 422 and "kind" in bad.text
    assert session.plant is None
    good = request("PUT", "/api/plant", json={"kind": "mujoco"})
    assert good.status_code == 200 and good.json()["kind"] == "mujoco"
    assert request("GET", "/api/state").json()["plant"]["kind"] == "mujoco"
    session.load(scenario.read("s4-gaze"))  # another scenario comes with its own plant
    assert request("GET", "/api/state").json()["plant"] == {"kind": "kinematic"}


def test_the_viewer_gets_the_commanded_arm_only_while_the_simulated_one_lags_it():
    """A plant with 0.1 s of latency lags its commands by more than GHOST_SHOWN; the ghost is then
    the commanded joints, and none on a plant that keeps up (s1's lags less than 1 mrad)."""
    lagging = {**shipped("s1-vertical"), "plant": {"kind": "mujoco", "latency": 0.1}}
    session = Session(scenario.validate(lagging))
    assert session.snapshot().q_command is None  # at rest, where it was commanded
    shown = 0
    for _ in range(60):
        session.tick()
        ghost = session.snapshot().q_command
        lag = np.abs(session.q_command - session.q).max()
        assert (ghost is not None) == (lag > GHOST_SHOWN)
        if ghost is not None:
            np.testing.assert_array_equal(ghost, session.q_command)
            shown += 1
    assert shown > 0
    session.set_plant("kinematic")
    session.tick()
    assert session.snapshot().q_command is None


def test_the_live_scene_as_a_scenario_carries_the_plant():
    session = Session(scenario.read("s1-vertical"), plant="mujoco")
    data = session.as_scenario()
    assert data["plant"]["kind"] == "mujoco"
    assert scenario.validate(data).data["plant"]["kind"] == "mujoco"


def test_the_3d_page_draws_the_ghost_while_the_arm_lags_and_hides_it_after():
    """The viewer's frames (without a browser): the ghost's root is visible exactly while the
    snapshot carries the commanded joints, its joints then placed by them; the panel reports the plant."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    try:
        lagging = {**shipped("s1-vertical"), "plant": {"kind": "mujoco", "latency": 0.1}}
        session = Session(scenario.validate(lagging))
        viewer = Viewer(server, session, ControlLoop(session), Tuner(session))
        viewer._draw(plots=True)
        assert not viewer.scene.ghost._root.visible and viewer.panels.physics.value
        seen = False
        for _ in range(60):
            session.tick()
            viewer._draw(plots=True)
            lags = session.snapshot().q_command is not None
            assert viewer.scene.ghost._root.visible == lags
            seen |= lags
        assert seen and "contact 0 N" in viewer.panels.status.content
        session.set_plant("kinematic")
        session.tick()
        viewer._draw(plots=True)
        assert not viewer.scene.ghost._root.visible and viewer.scene.robot._root.visible
    finally:
        server.stop()
