"""The plant (docs/method.md §15): a MuJoCo robot with mass, servos and contacts that the
controller drives and reads back. The safety distances are measured on the simulated joints by
coal, not by the controller's geometry."""

import copy

import coal
import numpy as np
import pinocchio as pin
import pytest

from solver import compiled, runner, scenario
from solver.errors import PlantError, ScenarioError
from solver.geometry import Obstacle
from solver.kinematics import KinematicState
from solver.offline_person import OfflinePerson, human_of
from solver.plant import PART_FORCE_LIMIT, MujocoPlant, person_contacts, servo_gains
from solver.robots import load_robot
from tests.conftest import Q_HOME, run, shipped

MUJOCO = {"kind": "mujoco"}


@pytest.mark.parametrize(
    ("plant", "field"),
    [
        ({"kind": "ode"}, "plant.kind"),
        ({"servo": "torque"}, "plant.servo"),
        ({"latency": -0.01}, "plant.latency"),
        ({"latency": "1"}, "plant.latency"),
        ({"encoder_noise": 1.0}, "plant.encoder_noise"),
        ({"seed": 1.5}, "plant.seed"),
        ({"lag": 0.1}, "plant.lag"),
        ([], "plant"),
    ],
)
def test_a_bad_plant_section_names_its_field(plant, field):
    data = {**shipped("s1-vertical"), "plant": plant}
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")) as error:
        scenario.validate(data)
    assert error.value.field == field


def test_the_kinematic_plant_is_the_default_and_stays_compiled(monkeypatch):
    calls = []
    real = compiled.CompiledPeriod.run
    monkeypatch.setattr(compiled.CompiledPeriod, "run", lambda *a, **k: calls.append(1) or real(*a, **k))
    data = shipped("s3-obstacle-elbow")
    default = run(data)
    explicit = run(data, plant={"kind": "kinematic"})
    assert len(calls) == (2 if compiled.available() else 0)
    for key in ("q_command", "contact_force", "contact_with"):
        assert key not in default
    assert "max_contact_force" not in default["summary"]

    def timeless(result):
        out = {k: v for k, v in result.items() if k != "solve_time_us"}
        out["summary"] = {k: v for k, v in result["summary"].items() if k != "median_solve_time_us"}
        return out

    assert timeless(default) == timeless(explicit)


# -- the plant is real ---------------------------------------------------------------------------


def held(robot_name, q0, gravity_compensation, periods=150):
    """The joints after holding ``q0`` (zero command) for ``periods`` control periods."""
    robot = load_robot(robot_name)
    plant = MujocoPlant(robot, np.array(q0), 0.01, scenario.validate_plant(MUJOCO), [], None, gravity_compensation)
    for _ in range(periods):
        plant.advance(np.zeros(robot.nv))
    return plant.q


@pytest.mark.parametrize("robot_name", ["baxter_right", "panda"])
def test_a_servo_without_gravity_compensation_sags_by_gravity_over_its_stiffness(robot_name):
    robot = load_robot(robot_name)
    q0 = np.array(Q_HOME if robot_name == "baxter_right" else [0.2, -0.3, 0.1, -2.0, 0.1, 1.8, 0.6])
    assert np.abs(held(robot_name, q0, True) - q0).max() < 1e-6  # compensated, the arm holds still
    sag = held(robot_name, q0, False) - q0
    # Hand computation: at rest the servo's stiffness holds gravity, kp·Δq = −g(q0) (to first order).
    gravity = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q0)
    kp, _ = servo_gains(robot, q0)
    expected = -gravity / kp
    loaded = np.abs(gravity) > 5.0  # [N·m] the joints that carry the arm's weight
    assert np.abs(sag[loaded]).min() > 1e-4  # it sags, visibly
    np.testing.assert_allclose(sag[loaded], expected[loaded], rtol=0.25)


def test_a_box_in_the_way_is_touched_and_its_force_measured():
    data = shipped("s1-vertical")  # the hand rises 0.2 m; a box sits 0.1 m above it
    hand = load_robot("baxter_right").ee_pose(np.array(Q_HOME)).translation
    box = {"id": "lid", "shape": "box", "center": (hand + [0.0, 0.0, 0.2]).tolist(), "size": [0.3, 0.3, 0.05]}
    result = run(data, obstacles=[box], collision={"enabled": False}, plant=MUJOCO)
    force = np.array(result["contact_force"])
    assert set(result["contact_with"]) == {None, "lid"}
    assert force.max() > 20.0  # the position servo presses on toward its target [N]
    assert result["summary"]["max_contact_force"] == force.max()
    assert result["summary"]["person_contacts"] == {} and not result["summary"]["contact_limit_exceeded"]
    free = run(data, plant=MUJOCO)
    assert max(free["contact_force"]) == 0.0 and set(free["contact_with"]) == {None}


def test_a_plant_that_goes_unstable_raises_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo logs its warning to MUJOCO_LOG.TXT in the working folder
    robot = load_robot("baxter_right")
    plant = MujocoPlant(robot, np.array(Q_HOME), 0.01, scenario.validate_plant(MUJOCO), [])
    plant.data.qvel[:] = np.nan
    with pytest.raises(PlantError, match="unstable"):
        plant.advance(np.zeros(robot.nv))


# -- independent distances: coal on the simulated joints ------------------------------------------


def _capsule(a, b, radius):
    axis = b - a
    length = float(np.linalg.norm(axis))
    z = axis / length if length > 1e-12 else np.array([0.0, 0.0, 1.0])
    x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return coal.Capsule(float(radius), length), coal.Transform3s(np.column_stack([x, np.cross(z, x), z]), (a + b) / 2)


def _shape(obstacle: Obstacle):
    if obstacle.shape == "box":
        return coal.Box(*map(float, obstacle.size)), coal.Transform3s(obstacle.rotation, obstacle.center)
    return _capsule(obstacle.a, obstacle.b, obstacle.radius)


def smallest_distance(robot, q, others) -> float:
    """The smallest distance between the robot's capsules at ``q`` and the coal shapes ``others``."""
    state = KinematicState(robot, q)
    request, best = coal.DistanceRequest(), np.inf
    for (a, b), radius in zip(state.capsule_ends, robot.capsule_radii):
        mine = _capsule(a, b, radius)
        for shape, placement in others:
            best = min(best, coal.distance(mine[0], mine[1], shape, placement, request, coal.DistanceResult()))
    return best


def distances_of(data: dict, result: dict) -> list[float]:
    """Per period, the smallest robot–obstacle and robot–person distance (the true person) [m]."""
    loaded = scenario.validate(data)
    robot, obstacles = loaded.robot, [Obstacle.from_dict(o) for o in loaded.data["obstacles"]]
    person = OfflinePerson(loaded) if human_of(loaded) is not None else None
    out = []
    for t, q in zip(result["t"], result["q"]):
        others = [_shape(o.moved(t)) for o in obstacles]
        if person is not None:
            parts = person.true(t).figure().capsules()
            others += [_capsule(a, b, r) for (a, b), r in zip(parts.ends, parts.radius)]
        out.append(smallest_distance(robot, np.array(q), others) if others else np.inf)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", scenario.shipped())
def test_every_shipped_scenario_keeps_its_promises_on_the_plant(name):
    data = {**shipped(name), "plant": {"kind": "mujoco", "servo": "position"}}
    result = runner.run(scenario.validate(data))
    summary, d_s = result["summary"], scenario.validate(data).data["collision"]["d_s"]
    assert summary["fallbacks"] == 0
    assert summary["final_position_error"] <= 2e-3
    assert summary["max_contact_force"] == 0.0 and summary["contact_periods"] == 0
    assert min(distances_of(data, result)) >= d_s - 5e-3


def test_latency_and_encoder_noise_run_without_fallbacks():
    data = {**shipped("s3-obstacle-elbow"), "plant": {"kind": "mujoco", "latency": 0.03, "encoder_noise": 5e-4}}
    result = runner.run(scenario.validate(data))
    assert result["summary"]["fallbacks"] == 0
    assert result["summary"]["final_position_error"] <= 2e-3
    assert min(distances_of(data, result)) >= 0.05 - 5e-3


def test_without_the_prediction_a_latency_of_one_period_makes_the_tracking_ring(monkeypatch):
    # docs/method.md §15: the tracking of §1 corrects the whole error in one period; working from
    # joints that the commands in flight will still move, it corrects twice and rings.
    # On the reference plant (solver/plant.py), its estimate replaced by the reading as it is.
    monkeypatch.setattr(compiled, "plant_available", lambda: False)
    monkeypatch.setattr(MujocoPlant, "controller_joints", lambda self, reading: reading)
    result = run(shipped("s1-vertical"), plant={"kind": "mujoco", "latency": 0.01})
    assert result["summary"]["fallbacks"] > 0 or result["summary"]["max_position_error"] > 0.05


@pytest.mark.slow
def test_an_obstacle_that_comes_needs_at_most_its_travel_over_the_latency_as_margin():
    # docs/method.md §15: the controller sees the ball where it is and the arm where the commands in
    # flight will take it, so a ball coming at v may close in by up to v·latency more than the damper allows.
    data = shipped("s3-obstacle-elbow")
    ball = {**data["obstacles"][0], "center": [0.5, -0.6, 0.72], "velocity": [0.0, 0.1, 0.0]}
    data["obstacles"], latency, d_s = [ball], 0.1, 0.05
    closest = {}
    for name, plant, collision in [
        ("on time", MUJOCO, {}),
        ("late", {"kind": "mujoco", "latency": latency}, {}),
        ("late, with the margin", {"kind": "mujoco", "latency": latency}, {"d_s": d_s + 0.1 * latency}),
    ]:
        scene = {**data, "plant": plant, "collision": {**data["collision"], **collision}}
        result = runner.run(scenario.validate(scene))
        assert result["summary"]["fallbacks"] == 0
        closest[name] = min(distances_of(scene, result))
    assert closest["on time"] >= d_s - 1e-4
    assert d_s - 0.1 * latency <= closest["late"] < d_s - 5e-4  # the latency costs distance, within v·latency
    assert closest["late, with the margin"] >= d_s - 1e-4


# -- contacts with the person against ISO/TS 15066 ----------------------------------------------


def test_person_contacts_are_compared_with_the_limits_of_their_body_region():
    forces = [0.0, 120.0, 90.0, 170.0, 40.0, 0.0]
    touched = [None, "person.torso", "person.forearm_right", "person.forearm_right", "ball", None]
    summary = person_contacts(forces, touched)
    # Hand computation from ISO/TS 15066 Table A.2: the torso takes the abdomen's 110 N, the
    # forearm the lower arm's 160 N; transient contacts twice that.
    assert summary["person_contacts"] == {
        "torso": {"max_force": 120.0, "quasi_static_limit": 110.0, "transient_limit": 220.0, "exceeded": True},
        "forearm_right": {"max_force": 170.0, "quasi_static_limit": 160.0, "transient_limit": 320.0, "exceeded": True},
    }
    assert summary["contact_limit_exceeded"] and summary["max_contact_force"] == 170.0
    assert summary["contact_periods"] == 4
    assert not person_contacts([90.0], ["person.forearm_left"])["contact_limit_exceeded"]
    assert PART_FORCE_LIMIT["head"] == 65.0 and PART_FORCE_LIMIT["shoulder_left"] == 210.0


@pytest.mark.slow
def test_a_person_who_steps_into_an_unguarded_arm_is_touched_beyond_the_limit():
    data = copy.deepcopy(shipped("p5-coworker"))
    data["human"]["motion"][1]["velocity"] = [-0.5, 0.0, 0.0]  # they step 20 cm closer instead of 8
    # The damper and the monitor off: nothing keeps the arm from the coworker.
    result = run(data, collision={"enabled": False}, ssm={"enabled": False}, plant=MUJOCO)
    summary = result["summary"]
    touched = {w for w in result["contact_with"] if w is not None}
    assert touched and all(w.startswith("person.") for w in touched)
    for part, entry in summary["person_contacts"].items():
        forces = [f for f, w in zip(result["contact_force"], result["contact_with"]) if w == f"person.{part}"]
        assert entry["max_force"] == max(forces)
        assert entry["exceeded"] == (max(forces) > PART_FORCE_LIMIT[part])
    # measured: the torso pressed with 650 N, against the abdomen's 110 N
    assert summary["contact_limit_exceeded"] and summary["person_contacts"]["torso"]["max_force"] > 110.0
    guarded = run(data, plant=MUJOCO)["summary"]  # the same person, the arm guarded: no contact
    assert guarded["max_contact_force"] == 0.0 and guarded["fallbacks"] == 0


def test_a_tuning_spec_chooses_the_plant_of_its_trials():
    from solver.tune.search import apply_settings
    from solver.tune.spec import validate_spec

    spec = validate_spec({"name": "plant", "scenarios": ["s1-vertical"], "fixed": {"plant": {"kind": "mujoco"}}})
    assert scenario.validate(apply_settings(spec.scenarios[0], {}, spec.fixed)).data["plant"]["kind"] == "mujoco"
    with pytest.raises(ScenarioError, match=r"fixed\.plant\.latency"):
        validate_spec({"name": "plant", "scenarios": ["s1-vertical"], "fixed": {"plant": {"latency": -1}}})
