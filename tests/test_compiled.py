"""The compiled period (core/) against the Python one, its oracle: the same QP for every term and
combination on random states, the person's body and motion and speed and separation monitoring
included, the same runs on every scenario, the same promises under faults."""

import copy
from dataclasses import replace
from unittest import mock

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import lsq_linear

from solver import compiled, runner, scenario
from solver.controller import LATCH_PERIODS, Controller
from solver.geometry import Obstacle, closest_points_swept
from solver.kinematics import KinematicState
from solver.person import JOINTS, Body
from solver.qp import INFINITY, QpSolver
from solver.robots import BUILT_IN, load_robot
from solver.terms import Human, Period
from tests import test_person, test_ssm
from tests.conftest import Q_HOME, shipped

DT = 0.01
ROBOTS = ("baxter_right", "panda", "baxter_both")
RUNGS = 5  # the fallback ladder's rungs, "ok" first
ARRAYS = ("H", "g", "A", "b", "C", "u", "lower", "upper")


def test_the_compiled_core_is_built():
    assert compiled.available(), "solver._core is missing: pip install -e ."


def test_the_backend_is_chosen_by_parameter_and_environment(monkeypatch):
    arm = load_robot("baxter_right")
    assert Controller(arm).compiled is not None
    assert Controller(arm, backend="python").compiled is None
    monkeypatch.setenv("COBOT_BACKEND", "python")
    assert Controller(arm).compiled is None
    assert Controller(arm, backend="compiled").compiled is not None
    with pytest.raises(ValueError, match="backend"):
        Controller(arm, backend="fortran")


def targets(robot, q, offset):
    """r(t + T) of every end effector: its pose at ``q`` moved by ``offset`` [m]."""
    state = KinematicState(robot, q)
    return [pin.SE3(ee.R, ee.p + offset) for ee in state.end_effectors]


def period_of(robot, q, offset, t=1.0, obstacles=(), human=None, lag=None, **kwargs):
    """The period at ``q`` toward targets moved by ``offset``; with r(t) moved by ``lag`` if given."""
    target, *others = targets(robot, q, offset)
    references = () if lag is None else tuple(targets(robot, q, lag))
    return Period(
        t=t,
        dt=DT,
        duration=2.0,
        target=target,
        other_targets=tuple(others),
        obstacles=list(obstacles),
        human=human,
        references=references,
        **kwargs,
    )


def person_near(rng, state: KinematicState, spread: float = 0.25) -> Human:
    """A person standing near a random robot capsule (``spread`` [m] the deviation of their
    centre), turned at random: the whole body, some of its joints or none (the head sphere at the
    eyes), walking at a measured velocity, still, or with the velocity not measured."""
    ends = state.capsule_ends.reshape(-1, 3)
    centre = ends[rng.integers(len(ends))] + rng.normal(size=3) * spread - [0.0, 0.0, 0.3]
    joints = {k: (np.array(p) + centre).tolist() for k, p in test_ssm.standing(0, 0, rng.uniform(0, 6.3)).items()}
    kept = [name for name in JOINTS if rng.random() < 0.7]
    body = None if rng.random() < 0.2 else Body.from_dict({k: joints[k] for k in kept})
    velocity = [None, np.zeros(3), rng.normal(size=3) * 0.5][rng.integers(3)]
    return Human(centre + [0.0, 0.0, 0.62], rng.normal(size=3), body, velocity)


def ssm_values(draw, rng) -> dict:
    """Random speed and separation monitoring parameters, monitoring on or off."""
    return {
        "enabled": draw(st.booleans()),
        "human_speed": float(rng.uniform(0.0, 2.0)),
        "reaction_time": draw(st.sampled_from([0.0, 0.1, 0.3])),
        "deceleration": draw(st.sampled_from([0.5, 2.0, 10.0])),
        "intrusion": draw(st.sampled_from([0.0, 0.2])),
        "uncertainty": draw(st.sampled_from([0.0, 0.05])),
    }


@st.composite
def situations(draw):
    """A robot at a random state with obstacles of every shape near its bodies (capsules swept or
    not), a person (a gaze only, or a body near the arm that may walk), and random values for
    every section."""
    robot = load_robot(draw(st.sampled_from(ROBOTS)))
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    q = rng.uniform(robot.q_min, robot.q_max)
    state = KinematicState(robot, q)
    middles = (state.capsule_a + state.capsule_b) / 2
    obstacles = []
    for i in range(draw(st.integers(0, 4))):
        shape = draw(st.sampled_from(["sphere", "capsule", "box"]))
        center = middles[rng.integers(len(middles))] + rng.normal(size=3) * 0.12
        spec = {"id": f"o{i}", "shape": shape, "velocity": (rng.normal(size=3) * 0.05).tolist()}
        if shape == "sphere":
            spec |= {"center": center.tolist(), "radius": float(rng.uniform(0.02, 0.1))}
        elif shape == "capsule":
            half = rng.normal(size=3) * 0.1
            spec |= {"a": (center - half).tolist(), "b": (center + half).tolist(), "radius": 0.04}
        else:
            w, x, y, z = rng.normal(size=4)
            spec |= {"center": center.tolist(), "size": rng.uniform(0.05, 0.3, 3).tolist(), "orientation": [w, x, y, z]}
        obstacle = Obstacle.from_dict(spec)
        if shape == "capsule" and draw(st.booleans()):  # swept, as the live loop hands the walking person over
            obstacle.sweep = rng.normal(size=3) * 0.1
        obstacles.append(obstacle)
    human = draw(st.sampled_from(["none", "gaze", "body"]))
    if human == "gaze":
        human = Human(state.p_ee + rng.uniform(-1, 1, 3), rng.normal(size=3))
    else:
        human = person_near(rng, state) if human == "body" else None
    values = {
        "": {"q_weight": draw(st.sampled_from([0.1, 1.0, 10.0]))},
        "joint_limits": {"rho_i": draw(st.sampled_from([0.1, 0.3])), "xi": draw(st.sampled_from([0.5, 2.0]))},
        "collision": {
            "enabled": draw(st.booleans()),
            "d_i": draw(st.sampled_from([0.15, 0.4])),
            "xi": draw(st.sampled_from([0.5, 1.0])),
        },
        "manipulability": {
            "alpha": draw(st.sampled_from([0.0, 5000.0, 1e6])),
            "order": draw(st.sampled_from([1, 2])),
            "approach": draw(st.sampled_from(["linear", "quadratic"])),
            "gradient": draw(st.sampled_from(["analytic", "numeric"])),
        },
        "human": {
            "beta": draw(st.sampled_from([0.0, 10.0, 1000.0])),
            "approach": draw(st.sampled_from(["linear", "quadratic"])),
            "model": draw(st.sampled_from(["ray", "line", "cone"])),
            "half_angle": draw(st.sampled_from([0.0, 15.0, 60.0])),
        },
        "relaxation": {
            "enabled": draw(st.booleans()),
            "t_rho": draw(st.sampled_from([0.3, 1.0, 5.0])),
            "q_low": draw(st.sampled_from([0.01, 100.0])),
            "profile": draw(st.sampled_from(["log", "value"])),
            "bound": rng.uniform(0.0, 30.0, 6).tolist(),
        },
        "singularity": {"enabled": draw(st.booleans()), "m_slow": 0.3, "m_stop": 0.1},
        "ssm": ssm_values(draw, rng),
    }
    previous = rng.uniform(-0.5, 0.5, robot.nv) * robot.v_max
    offset = rng.uniform(-0.003, 0.003, 3)
    lag = rng.uniform(-0.05, 0.05, 3) if draw(st.booleans()) else None
    t = float(rng.choice([rng.uniform(0, 2), rng.uniform(1.8, 2.0)]))  # the closing ramp often
    period = period_of(robot, q, offset, t=t, obstacles=obstacles, human=human, lag=lag)
    return robot, values, q, (previous, float(rng.choice([1.0, rng.uniform(0, 1)]))), period


@st.composite
def person_situations(draw):
    """The person alone: a body near the arm that may walk, speed and separation monitoring on,
    the damper on or off, the secondary objectives off; the task heading anywhere at up to 0.3 m/s."""
    robot = load_robot(draw(st.sampled_from(ROBOTS)))
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    q = rng.uniform(robot.q_min, robot.q_max)
    values = {
        "manipulability": {"alpha": 0.0},
        "human": {"beta": 0.0},
        "relaxation": {"enabled": False},
        "collision": {"enabled": draw(st.booleans())},
        "singularity": {"enabled": draw(st.booleans()), "m_slow": 0.3, "m_stop": 0.1},  # often slowing too
        "ssm": {**ssm_values(draw, rng), "enabled": True},
    }
    previous = rng.uniform(-0.05, 0.05, robot.nv) * robot.v_max
    lag = rng.uniform(-0.01, 0.01, 3) if draw(st.booleans()) else None
    human = person_near(rng, KinematicState(robot, q), spread=draw(st.sampled_from([0.25, 0.6])))
    period = period_of(robot, q, rng.uniform(-0.003, 0.003, 3), human=human, lag=lag)
    return robot, values, q, (previous, float(rng.choice([1.0, rng.uniform(0, 1)]))), period


def controller_after(robot, values, backend: str, carried) -> Controller:
    """A controller whose previous command and monitor scale are ``carried``."""
    controller = Controller(robot, DT, values, backend=backend)
    controller.previous_qd, controller.previous_ssm_scale = carried
    return controller


def python_problems(robot, values, q, carried, period):
    """The QP of every rung of the Python ladder by rung: its solver is replaced by one that
    records the problem and fails, so that every rung is assembled. With a person who shapes the
    QP, the ladder also asks whether the period solves without them, after the first rung: that
    problem is left out.
    A person inside the keep-out distance starts a protective stop, whose one QP is "rung" RUNGS."""
    controller = controller_after(robot, values, "python", carried)
    problems = []
    with mock.patch.object(QpSolver, "solve", lambda self, problem: problems.append(problem)):
        controller.step(q, period)
    if controller.protective and len(problems) == 1:
        return {RUNGS: problems[0]}
    if len(problems) == RUNGS + 1:  # the period without the person, asked after the first rung
        del problems[1]
    return dict(enumerate(problems))


def compiled_problems(robot, values, q, carried, period):
    controller = controller_after(robot, values, "compiled", carried)
    return [controller.compiled.assemble(controller, q, period, rung) for rung in range(RUNGS + 1)]


def relative_deviation(expected: np.ndarray, actual: np.ndarray) -> float:
    """Largest |actual − expected| over the largest |expected| (absent bounds ±1e20 compared exactly)."""
    assert expected.shape == actual.shape
    if not expected.size:
        return 0.0
    absent = np.abs(expected) == INFINITY
    np.testing.assert_array_equal(actual[absent], expected[absent])
    scale = max(float(np.abs(expected[~absent]).max(initial=0.0)), 1e-12)
    return float(np.abs(actual[~absent] - expected[~absent]).max(initial=0.0)) / scale


def test_state_outputs_match_the_python_kinematics():
    for name in ROBOTS:
        robot = load_robot(name)
        q = robot.random_configuration(np.random.default_rng(1))
        command = Controller(robot, DT, backend="compiled").step(q, period_of(robot, q, np.zeros(3)))
        expected = KinematicState(robot, q)
        state = command.state
        np.testing.assert_allclose(state.J, expected.J, rtol=0, atol=1e-12)
        np.testing.assert_allclose(state.capsule_ends, expected.capsule_ends, rtol=0, atol=1e-12)
        for mine, theirs in zip(state.end_effectors, expected.end_effectors):
            np.testing.assert_allclose(mine.p, theirs.p, atol=1e-12)
            np.testing.assert_allclose(mine.R, theirs.R, atol=1e-12)
        assert state.m == pytest.approx(expected.m, rel=1e-12)
        np.testing.assert_allclose(state.manipulability_gradient, expected.manipulability_gradient, atol=1e-12)
        point = expected.capsule_a[0][None]
        np.testing.assert_allclose(
            state.point_jacobians(robot.capsule_joints[:1], point),
            expected.point_jacobians(robot.capsule_joints[:1], point),
            atol=1e-12,
        )


def tolerance(values: dict, name: str, rung: int, conditioning: float) -> float:
    """How closely the compiled QP's array ``name`` follows Python's: 1e-9 relative, except where
    the Python oracle is itself finite differences of rounded values and is only as exact as that
    rounding divided by the step. There both paths difference the same formula, and the bound is
    that noise: the numeric ∇m, central differences (h = 1e-6) of m = √det(J Jᵀ), whose rounding
    grows with ``conditioning``, the condition number of J Jᵀ; H_m by central differences of the
    exact ∇m (2h = 2e-5), scaled by α T² (up to 100 here); the papers' H_m, second differences of
    m over 4h² = 4e-10. Largest deviations over 1000 random states: 3.1e-11, 2.4e-8, 6.3e-8 and
    5.8e-5; near singularities, where the conditioning is 1e6 or more, they grow with it: the
    numeric ∇m 2.0e-6 at 2.2e7 (m 1.5e-4), the papers' H_m 2.2e-3 at 1.8e6. Hence each bound,
    or that share of the conditioning where larger."""
    manipulability = values["manipulability"]
    if rung >= 2 or manipulability["alpha"] == 0:  # the secondary objectives are off
        return 1e-9
    second_order = manipulability["approach"] == "linear" and manipulability["order"] == 2
    if manipulability["gradient"] == "numeric":
        if second_order and name == "H":
            return max(1e-3, 1e-8 * conditioning)
        return max(1e-6, 1e-11 * conditioning) if name in ("g", "A") else 1e-9
    return max(1e-6, 1e-11 * conditioning) if second_order and name == "H" else 1e-9


def arrays(problem) -> dict[str, np.ndarray]:
    """The QP's arrays without its vacuous rows: a monitored pair whose v_max is 0 and whose row
    nᵀ J_p is rounding noise (a capsule moving across n) is kept or dropped by the sign of that
    noise, which no two computations share; its row says 0 ≤ 0 up to 1e-16 either way."""
    found = {name: np.asarray(problem[name]) for name in ARRAYS}
    vacuous = (np.abs(found["C"]).max(axis=1, initial=0.0) < 1e-14) & (found["u"] == 0.0)
    found["C"], found["u"] = found["C"][~vacuous], found["u"][~vacuous]
    return found


def assert_same_qp(situation) -> None:
    robot, values, q, carried, period = situation
    expected = python_problems(robot, values, q, carried, period)
    actual = compiled_problems(robot, values, q, carried, period)
    assert len(expected) in (1, RUNGS) and all(p is not None for p in actual)
    J = KinematicState(robot, q).J[:6]
    conditioning = np.linalg.cond(J @ J.T)
    for rung, python in expected.items():
        python, core = arrays({name: getattr(python, name) for name in ARRAYS}), arrays(actual[rung])
        for name in ARRAYS:
            deviation = relative_deviation(python[name], core[name])
            bound = tolerance(values, name, rung, conditioning)
            assert deviation <= bound, f"rung {rung}, {name}: {deviation:.3g}"


@pytest.mark.slow
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(situations())
def test_every_rung_assembles_the_same_qp(situation):
    assert_same_qp(situation)


@pytest.mark.slow
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(person_situations())
def test_with_the_person_alone_every_rung_assembles_the_same_qp(situation):
    """The person's swept body among the obstacles and speed and separation monitoring's scale
    and rows, with no other term to hide them."""
    assert_same_qp(situation)


@pytest.mark.slow
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(person_situations())
def test_with_the_person_a_period_commands_and_reports_the_same(situation):
    """The whole period, solved: the command, the status (the monitor's before the guard's), the
    pace, the monitor's scale carried to the next period, the damper's pairs and the monitored
    pairs (the app draws the closest)."""
    robot, values, q, carried, period = situation
    python, core = (controller_after(robot, values, backend, carried) for backend in ("python", "compiled"))
    expected, actual = python.step(q, period), core.step(q, period)
    assert actual.status == expected.status
    np.testing.assert_allclose(actual.qd, expected.qd, rtol=0, atol=1e-9)
    assert actual.time_scale == pytest.approx(expected.time_scale, abs=1e-12)
    assert core.previous_ssm_scale == pytest.approx(python.previous_ssm_scale, abs=1e-12)
    for what in ("pairs", "separation"):
        assert (what in actual.info) == (what in expected.info), what
    if "pairs" in expected.info:
        assert_same_pairs(actual.info["pairs"], expected.info["pairs"])
    if "separation" in expected.info:
        watch, theirs = actual.info["separation"], expected.info["separation"]
        assert_same_pairs(watch.pairs, theirs.pairs)
        assert watch.closest == theirs.closest
        for name in ("human_speed", "allowed", "rows"):
            np.testing.assert_allclose(getattr(watch, name), getattr(theirs, name), rtol=0, atol=1e-12, err_msg=name)


def assert_same_pairs(mine, theirs) -> None:
    np.testing.assert_array_equal(mine.body, theirs.body)
    np.testing.assert_array_equal(mine.obstacle, theirs.obstacle)
    for name in ("distance", "p_robot", "p_obstacle", "normal"):
        np.testing.assert_allclose(getattr(mine, name), getattr(theirs, name), rtol=0, atol=1e-12, err_msg=name)


def test_the_swept_closest_points_are_the_python_ones():
    """core/geometry's segment–parallelogram closest points on the brute-force cases of
    tests/test_person.py (random, a sphere swept, swept along its own axis, crossing, parallel):
    the same distance, points on the segment and on the parallelogram, and Python's points
    wherever they are unique (parallel shapes have a continuum of closest points)."""
    same = 0
    for ends, w in test_person.swept_cases(np.random.default_rng(3)):
        (c1,), (c2,) = closest_points_swept(ends[None], w[None])
        p1, p2 = compiled._core.closest_points_swept(*ends, w)
        assert np.linalg.norm(p2 - p1) == pytest.approx(np.linalg.norm(c2 - c1), abs=1e-12)
        s, off = test_person.on_segment(p1, ends[0], ends[1])
        assert -1e-9 <= s <= 1 + 1e-9 and off < 1e-9
        inside = lsq_linear(np.array([ends[3] - ends[2], w]).T, p2 - ends[2], bounds=(0.0, 1.0), method="bvls")
        assert np.linalg.norm(inside.fun) < 1e-9
        same += np.abs(np.concatenate((p1 - c1, p2 - c2))).max() <= 1e-12
    assert same >= 240  # all but the segments parallel to the parallelogram (30 of 270)


def both_backends(data: dict) -> tuple[dict, dict]:
    """The run of ``data`` on the Python path and on the compiled one, period by period in
    runner's loop (as the live loop steps; tests/test_compiled_runs.py compares whole compiled
    runs), which runs every period (no silent fallback to the Python path)."""
    results = []
    for backend in ("python", "compiled"):
        make = lambda *args, backend=backend, **kwargs: Controller(*args, backend=backend, **kwargs)  # noqa: E731
        with (
            mock.patch.object(runner, "Controller", make),
            mock.patch.object(
                compiled.CompiledPeriod, "step", autospec=True, side_effect=compiled.CompiledPeriod.step
            ) as step,
            mock.patch.object(compiled.CompiledPeriod, "covers_run", return_value=False),
        ):
            results.append(runner.run(scenario.validate(copy.deepcopy(data))))
        assert step.call_count == (len(results[-1]["t"]) - 1 if backend == "compiled" else 0)
    return results[0], results[1]


def assert_same_run(python: dict, core: dict) -> None:
    assert core["status"] == python["status"]
    np.testing.assert_allclose(np.array(core["q"]), np.array(python["q"]), rtol=0, atol=1e-8)


@pytest.mark.slow
@pytest.mark.parametrize("name", scenario.shipped())
def test_shipped_scenarios_run_the_same(name):
    assert_same_run(*both_backends(scenario.read(name).data))


def with_sections(data: dict, **sections) -> dict:
    data = copy.deepcopy(data)
    for key, value in sections.items():
        data[key] = {**data.get(key, {}), **value}
    return data


# The variants the other test modules run (test_papers, test_safety, test_invariants).
VARIANTS = {
    "s1 without alpha": ("s1-vertical", {"manipulability": {"alpha": 0.0}}),
    "s1 second order": ("s1-vertical", {"manipulability": {"order": 2}}),
    "s1 numeric gradient": ("s1-vertical", {"manipulability": {"gradient": "numeric"}}),
    "s1 quadratic": ("s1-vertical", {"manipulability": {"approach": "quadratic", "alpha": 1e6}}),
    "s3 without the damper": ("s3-obstacle-elbow", {"collision": {"enabled": False}}),
    "s4 strict": ("s4-gaze", {"relaxation": {"enabled": False}}),
    "s4 strict linear": ("s4-gaze", {"relaxation": {"enabled": False}, "human": {"approach": "linear"}}),
    "s4 strict line": ("s4-gaze", {"relaxation": {"enabled": False}, "human": {"model": "line"}}),
    "s4 view cone": ("s4-gaze", {"human": {"model": "cone", "half_angle": 10.0}}),
    "s2 guarded": (
        "s2-singularity",
        {
            "trajectory": {"duration": 3.0, "goal": {"offset": [0.2, -0.38, -0.11]}},
            "relaxation": {"enabled": False},
            "manipulability": {"alpha": 0.0},
            "singularity": {"m_slow": 0.3, "m_stop": 0.1},
        },
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("variant", VARIANTS)
def test_test_scenarios_run_the_same(variant):
    name, sections = VARIANTS[variant]
    assert_same_run(*both_backends(with_sections(shipped(name), **sections)))


# The person's runs of tests/test_ssm.py and tests/test_person.py, and s5 with the damper's sweep
# longer and monitoring off (the moving body as obstacles alone).
PERSON_RUNS = {
    **test_ssm.SCENARIOS,
    "a full body beside the path": test_person.VALID,
    "a full body walking toward the hand": test_person.with_human(
        motion=[{"from": 0.05, "to": 0.2, "velocity": [-0.6, 0.0, 0.0]}]
    ),
    "s5 without monitoring, a 0.3 s sweep": with_sections(
        shipped("s5-coworker"), ssm={"enabled": False, "reaction_time": 0.3}
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", PERSON_RUNS)
def test_the_persons_runs_run_the_same(name):
    python, core = both_backends(PERSON_RUNS[name])
    assert_same_run(python, core)
    np.testing.assert_allclose(np.array(core["speed_scale"][:-1]), python["speed_scale"][:-1], rtol=0, atol=1e-9)


def test_a_moving_obstacle_and_a_box_run_the_same():
    base = shipped("s3-obstacle-elbow")
    ball = dict(base["obstacles"][0], center=[0.6, -0.3, 0.62], velocity=[-0.03, -0.03, 0.0])
    box = {"id": "box", "shape": "box", "center": [0.75, -0.35, 0.3], "size": [0.2, 0.1, 0.1]}
    assert_same_run(*both_backends(dict(base, obstacles=[ball, box])))


def test_both_hands_of_baxter_run_the_same():
    data = {
        "name": "both",
        "robot": "baxter_both",
        "q0": list(BUILT_IN["baxter_both"].q_home),
        "trajectory": {"duration": 1.0, "goal": {"offset": [0.05, 0.0, 0.05]}},
        "manipulability": {"alpha": 5000.0},
    }
    assert_same_run(*both_backends(data))


# -- the safety promises on the compiled path: injected faults, NaN state, the latch --------------

ARM = load_robot("baxter_right")


def compiled_controller(values=None) -> Controller:
    return Controller(ARM, DT, values, backend="compiled")


@pytest.mark.parametrize("fault", [("fail", 0.0), ("value", np.nan), ("value", 1e6), ("value", 1e3)])
def test_a_broken_solver_ends_in_a_safe_stop(fault):
    controller = compiled_controller()
    controller.compiled.inject_fault(*fault)
    q = np.array(Q_HOME)
    command = controller.step(q, period_of(ARM, q, np.array([0.0, 0.0, 0.001])))
    assert command.status == "stopped"
    np.testing.assert_array_equal(command.qd, 0.0)


def test_a_solver_failing_once_falls_back_one_rung():
    controller = compiled_controller({"manipulability": {"alpha": 5000.0}})
    controller.compiled.inject_fault("fail", calls=1)
    q = np.array(Q_HOME)
    command = controller.step(q, period_of(ARM, q, np.array([0.0, 0.0, 0.001])))
    assert command.status == "relaxed"
    lower, upper = controller.joint_limits.bounds(command.state, DT, np.zeros(7))
    assert np.all(command.qd >= lower) and np.all(command.qd <= upper)


def test_a_solver_failing_at_chosen_periods_is_survived():
    controller = compiled_controller({"manipulability": {"alpha": 5000.0}})
    failing = set(range(40, 60)) | {100, 101}
    q, previous = np.array(Q_HOME), np.zeros(7)
    for k in range(150):
        controller.compiled.inject_fault("fail" if k in failing else "none")
        command = controller.step(q, period_of(ARM, q, np.array([0.0, 0.0, 0.0005])))
        assert np.isfinite(command.qd).all()
        assert np.all(np.abs(command.qd - previous) <= ARM.a_max * DT + 1e-12)
        assert (command.status == "stopped") == (k in failing)
        previous, q = command.qd, q + DT * command.qd
    assert np.abs(previous).max() > 0  # it resumed after the faults


def test_a_persistent_fault_latches_until_reset():
    controller = compiled_controller()
    controller.compiled.inject_fault("fail")
    q = np.array(Q_HOME)
    statuses = [
        controller.step(q, period_of(ARM, q, np.array([0, 0, 0.0005]))).status for _ in range(LATCH_PERIODS + 5)
    ]
    assert statuses[LATCH_PERIODS - 1] == "stopped" and statuses[-1] == "fault_latched"
    controller.compiled.inject_fault("none")
    assert controller.step(q, period_of(ARM, q, np.array([0, 0, 0.0005]))).status == "fault_latched"
    controller.reset()
    assert controller.step(q, period_of(ARM, q, np.array([0, 0, 0.0005]))).status == "ok"


def test_a_nan_joint_decelerates_to_rest_as_in_python():
    commands = {}
    for backend in ("python", "compiled"):
        controller = Controller(ARM, DT, backend=backend)
        q = np.array(Q_HOME)
        for _ in range(10):
            moving = controller.step(q, period_of(ARM, q, np.array([0.0, 0.0, 0.002])))
            q = q + DT * moving.qd
        broken = q.copy()
        broken[1] = np.nan
        commands[backend] = controller.step(broken, period_of(ARM, q, np.array([0.0, 0.0, 0.002])))
    assert commands["compiled"].status == commands["python"].status == "stopped"
    np.testing.assert_allclose(commands["compiled"].qd, commands["python"].qd, rtol=0, atol=1e-12)


def test_a_nan_reference_takes_the_same_path_as_in_python():
    commands = {}
    for backend in ("python", "compiled"):
        controller = Controller(ARM, DT, {"relaxation": {"enabled": True}}, backend=backend)
        q = np.array(Q_HOME)
        period = period_of(ARM, q, np.array([0.0, 0.0, 0.001]), lag=np.full(3, np.nan))
        commands[backend] = [controller.step(q, period) for _ in range(3)]
    assert [c.status for c in commands["compiled"]] == [c.status for c in commands["python"]]
    for mine, theirs in zip(commands["compiled"], commands["python"]):
        np.testing.assert_allclose(mine.qd, theirs.qd, rtol=0, atol=1e-9)


def test_bad_sizes_raise_value_errors():
    controller = compiled_controller()
    q = np.array(Q_HOME)
    with pytest.raises(ValueError):
        controller.step(q[:5], period_of(ARM, q, np.zeros(3)))
    two_targets = replace(period_of(ARM, q, np.zeros(3)), other_targets=(pin.SE3.Identity(),))
    with pytest.raises(ValueError, match="targets"):
        controller.step(q, two_targets)
