"""Scenario files (docs/scenarios.md) ⇄ objects, with validation that names the offending key."""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from solver.errors import ModelError, ScenarioError
from solver.files import asset, file_or_shipped, parse_json, read_text
from solver.params import integer, number, string, vector
from solver.person import JOINTS, PARTS, RADII, Motion
from solver.recording import Recording, load_track
from solver.robot import RobotModel
from solver.robots import load_robot
from solver.terms import TERM_CLASSES

SCENARIOS = asset("scenarios")
TOP_LEVEL = {
    "name",
    "description",
    "robot",
    "q0",
    "dt",
    "q_weight",
    "trajectory",
    "obstacles",
    "human",
    "plant",
    *(cls.section for cls in TERM_CLASSES if cls.section),
}
SHAPE_KEYS = {
    "sphere": ({"center", "radius"}, set()),
    "box": ({"center", "size"}, {"orientation"}),
    "capsule": ({"a", "b", "radius"}, set()),
}
MAX_DURATION = 3600.0  # [s]
# Finite is not enough: a goal 1e300 m away is finite, and ProxQP then spends about a second
# on each solve. Every scenario (run offline, loaded live, or tuned) and every API body is
# held to these bounds.
WORKSPACE = 100.0  # [m] bound on every coordinate of a position, far beyond any arm's reach
MAX_SPEED = 10.0  # [m/s] bound on each component of an obstacle's own velocity
MAX_DIRECTION = 1e3  # bound on a gaze direction's components (its length does not matter)
MAX_RADIUS = 1.0  # [m] bound on a body part's radius
MAX_PART_LENGTH = 1.0  # [m] bound on a body part's length: a person's longest, the torso, is well under it
MAX_OBSTACLE_RADIUS = 10.0  # [m] bound on a sphere's or capsule's radius
MAX_BOX_SIZE = 20.0  # [m] bound on a box's edge
MAX_PLAYBACK_RATE = 10.0  # bound on a recording's playback speed
MAX_SENSOR_RATE = 1000.0  # [Hz] bound on a sensor's update rate
MAX_SENSOR_NOISE = 1.0  # [m] bound on a sensor's noise, far beyond any tracker's
MAX_SENSOR_LATENCY = 2.0  # [s] bound on a sensor's latency
PLANTS = ("kinematic", "mujoco")
SERVOS = ("position", "velocity")
MAX_PLANT_LATENCY = 1.0  # [s] bound on the plant's command latency
MAX_ENCODER_NOISE = 0.1  # [rad] bound on the joint readings' noise, far beyond any encoder's
# The keys of ``human`` that describe the person rather than the gaze term's parameters.
PERSON_KEYS = ("eye", "gaze", "body", "radii", "motion", "recording", "sensor")


@dataclass
class Scenario:
    """A validated scenario.

    Attributes:
        data: the scenario as JSON, with every default filled in.
        robot: the built-in robot it names.
    """

    data: dict[str, Any]
    robot: RobotModel

    @property
    def name(self) -> str:
        return self.data["name"]

    @property
    def q0(self) -> np.ndarray:
        return np.array(self.data["q0"])

    @property
    def dt(self) -> float:
        return self.data["dt"]

    def term_values(self) -> dict[str, dict]:
        """Parameter values by term section, ready for :class:`solver.controller.Controller`."""
        values = {cls.section: dict(self.data[cls.section]) for cls in TERM_CLASSES if cls.section}
        values[""] = {"q_weight": self.data["q_weight"]}
        for key in PERSON_KEYS:
            values["human"].pop(key, None)
        return values


def checked_object(value: Any, field: str, required: set[str], optional: set[str]) -> dict:
    """``value`` if it is an object with every ``required`` key and no key beyond ``optional``."""
    if not isinstance(value, dict):
        raise ScenarioError(field, f"expected an object, got {value!r}")
    prefix = f"{field}." if field else ""
    for key in value:
        if key not in required | optional:
            raise ScenarioError(f"{prefix}{key}", f"unknown key; known keys: {', '.join(sorted(required | optional))}")
    for key in sorted(required):
        if key not in value:
            raise ScenarioError(f"{prefix}{key}", "is required")
    return value


def position(value: Any, field: str) -> list[float]:
    """A point [m]: three finite coordinates within ±``WORKSPACE``."""
    return vector(value, 3, field, -WORKSPACE, WORKSPACE)


def _unit_quaternion(value: Any, field: str) -> list[float]:
    quaternion = vector(value, 4, field)
    norm = math.sqrt(sum(x * x for x in quaternion))
    if abs(norm - 1.0) > 1e-3:
        raise ScenarioError(field, f"expected a unit quaternion [w, x, y, z], got norm {norm:.6g}")
    return [x / norm for x in quaternion]


def _goal(value: Any, field: str) -> dict:
    if isinstance(value, dict) and "offset" in value:
        checked_object(value, field, {"offset"}, set())
        return {"offset": position(value["offset"], f"{field}.offset")}
    checked_object(value, field, {"position"}, {"orientation"})
    goal = {"position": position(value["position"], f"{field}.position")}
    if "orientation" in value:
        goal["orientation"] = _unit_quaternion(value["orientation"], f"{field}.orientation")
    return goal


def _duration(value: Any, field: str) -> float:
    return number(value, field, high=MAX_DURATION, above=0.0)


def validate_trajectory(value: Any, end_effectors: int = 1) -> dict:
    """A ``trajectory`` section, checked: either goal and duration, or waypoints.

    A robot with several end effectors moves each by the same offsets from its own start, so
    its goals must be offsets.
    """
    trajectory = _trajectory(value)
    goals = [w["goal"] for w in trajectory.get("waypoints", [trajectory])]
    for i, goal in enumerate(goals):
        if end_effectors > 1 and "offset" not in goal:
            where = f"trajectory.waypoints[{i}].goal" if "waypoints" in trajectory else "trajectory.goal"
            raise ScenarioError(where, f"expected an offset: the robot has {end_effectors} end effectors")
    return trajectory


def _trajectory(value: Any) -> dict:
    field = "trajectory"
    if isinstance(value, dict) and "waypoints" in value:
        checked_object(value, field, {"waypoints"}, {"duration"})
        steps = value["waypoints"]
        if not isinstance(steps, list) or not steps:
            raise ScenarioError(f"{field}.waypoints", f"expected a non-empty list, got {steps!r}")
        waypoints = []
        for i, step in enumerate(steps):
            where = f"{field}.waypoints[{i}]"
            checked_object(step, where, {"goal", "duration"}, set())
            waypoints.append(
                {
                    "goal": _goal(step["goal"], f"{where}.goal"),
                    "duration": _duration(step["duration"], f"{where}.duration"),
                }
            )
        total = sum(w["duration"] for w in waypoints)
        if "duration" in value and abs(_duration(value["duration"], f"{field}.duration") - total) > 1e-9:
            raise ScenarioError(f"{field}.duration", f"must equal the sum of the waypoint durations ({total})")
        return {"duration": total, "waypoints": waypoints}
    checked_object(value, field, {"duration", "goal"}, set())
    return {
        "duration": _duration(value["duration"], f"{field}.duration"),
        "goal": _goal(value["goal"], f"{field}.goal"),
    }


def validate_obstacle(value: Any, field: str, default_id: str) -> dict:
    """One obstacle in scenario form (docs/scenarios.md), checked; an absent id becomes ``default_id``."""
    if not isinstance(value, dict):
        raise ScenarioError(field, f"expected an object, got {value!r}")
    shape = value.get("shape")
    if shape not in SHAPE_KEYS:
        raise ScenarioError(f"{field}.shape", f"expected one of {', '.join(SHAPE_KEYS)}, got {shape!r}")
    required, optional = SHAPE_KEYS[shape]
    checked_object(value, field, required | {"shape"}, optional | {"id", "velocity"})
    obstacle_id = string(value.get("id", default_id), f"{field}.id", 64)
    out: dict[str, Any] = {"id": obstacle_id, "shape": shape}
    for key in ("center", "a", "b"):
        if key in value:
            out[key] = position(value[key], f"{field}.{key}")
    if "velocity" in value:
        out["velocity"] = vector(value["velocity"], 3, f"{field}.velocity", -MAX_SPEED, MAX_SPEED)
    if "radius" in value:
        out["radius"] = number(value["radius"], f"{field}.radius", high=MAX_OBSTACLE_RADIUS, above=0.0)
    if "size" in value:
        out["size"] = [
            number(s, f"{field}.size[{i}]", high=MAX_BOX_SIZE, above=0.0)
            for i, s in enumerate(vector(value["size"], 3, f"{field}.size"))
        ]
    if "orientation" in value:
        out["orientation"] = _unit_quaternion(value["orientation"], f"{field}.orientation")
    return out


def validate_obstacles(value: Any, field: str = "obstacles") -> list[dict]:
    """A list of obstacles with unique ids."""
    if not isinstance(value, list):
        raise ScenarioError(field, f"expected a list, got {value!r}")
    obstacles = [validate_obstacle(o, f"{field}[{i}]", f"obstacle{i}") for i, o in enumerate(value)]
    ids = [o["id"] for o in obstacles]
    for i, obstacle_id in enumerate(ids):
        if obstacle_id in ids[:i]:
            raise ScenarioError(f"{field}[{i}].id", f"duplicate id {obstacle_id!r}")
    return obstacles


def validate_gaze_pose(eye: Any, gaze: Any, field: str = "human") -> tuple[list[float], list[float]]:
    """The eye position [m] (within ±``WORKSPACE``) and a non-zero gaze direction (within ±``MAX_DIRECTION``)."""
    eye = position(eye, f"{field}.eye")
    gaze = vector(gaze, 3, f"{field}.gaze", -MAX_DIRECTION, MAX_DIRECTION)
    if math.sqrt(sum(g * g for g in gaze)) < 1e-9:
        raise ScenarioError(f"{field}.gaze", f"expected a non-zero direction, got {gaze}")
    return eye, gaze


def validate_body(value: Any, field: str = "human.body") -> dict[str, list[float]]:
    """A body's joints (docs/scenarios.md): an object from joint names (:data:`solver.person.JOINTS`,
    every one optional) to positions [m] within ±``WORKSPACE``; what a scenario's ``human.body``
    and a tracker's ``PUT /api/human`` body hold.

    Raises:
        ScenarioError: an unknown joint name, a position that is not three finite numbers or lies
            beyond ±``WORKSPACE`` (``human.body.wrist_left[2]``), a joint farther than
            ``MAX_PART_LENGTH`` from the joint its part starts at (``human.body.wrist_left``);
            nothing is changed.
    """
    checked_object(value, field, set(), set(JOINTS))
    joints = {name: position(value[name], f"{field}.{name}") for name in JOINTS if name in value}
    for _, _, first, second in PARTS:
        if first in joints and second in joints:
            length = math.dist(joints[first], joints[second])
            if length > MAX_PART_LENGTH:
                raise ScenarioError(
                    f"{field}.{second}",
                    f"{length:.3g} m from {first}; a body part is at most {MAX_PART_LENGTH:g} m long",
                )
    return joints


def validate_radii(value: Any, field: str = "human.radii") -> dict[str, float]:
    """Radius overrides of the body's parts [m] (keys of :data:`solver.person.RADII`, each
    optional, each > 0 and ≤ ``MAX_RADIUS``).

    Raises:
        ScenarioError: an unknown part, or a radius that is not a number in (0, ``MAX_RADIUS``].
    """
    checked_object(value, field, set(), set(RADII))
    return {key: number(value[key], f"{field}.{key}", high=MAX_RADIUS, above=0.0) for key in RADII if key in value}


def validate_motion(value: Any, field: str = "human.motion") -> list[dict]:
    """The person's motion in an offline run: a list of ``{"from", "to", "velocity"}`` entries,
    ``0 ≤ from < to ≤ MAX_DURATION`` [s], velocity components within ±``MAX_SPEED`` [m/s], no two
    entries overlapping in time (one may start where another ends).

    Raises:
        ScenarioError: naming the entry's field (``human.motion[1].from``: overlaps entry 0).
    """
    if not isinstance(value, list):
        raise ScenarioError(field, f"expected a list, got {value!r}")
    entries = []
    for i, entry in enumerate(value):
        where = f"{field}[{i}]"
        checked_object(entry, where, {"from", "to", "velocity"}, set())
        start = number(entry["from"], f"{where}.from", 0.0, MAX_DURATION)
        end = number(entry["to"], f"{where}.to", high=MAX_DURATION, above=start)
        velocity = vector(entry["velocity"], 3, f"{where}.velocity", -MAX_SPEED, MAX_SPEED)
        for j, other in enumerate(entries):
            if start < other["to"] and other["from"] < end:
                raise ScenarioError(
                    f"{where}.from", f"[{start}, {end}] s overlaps entry {j} ([{other['from']}, {other['to']}] s)"
                )
        entries.append({"from": start, "to": end, "velocity": velocity})
    return entries


def validate_sensor(value: Any, field: str = "human.sensor") -> dict:
    """What the controller gets of the true person (docs/scenarios.md), every default filled in:
    ``rate`` [Hz] in (0, ``MAX_SENSOR_RATE``] (30), ``noise`` [m] in [0, ``MAX_SENSOR_NOISE``] (0),
    ``latency`` [s] in [0, ``MAX_SENSOR_LATENCY``] (0), ``dropout`` in [0, 1) (0) and ``seed``, an
    integer in [0, 2³² − 1] (0).

    Raises:
        ScenarioError: an unknown key or a value out of range, named (``human.sensor.dropout``).
    """
    checked_object(value, field, set(), {"rate", "noise", "latency", "dropout", "seed"})
    dropout = number(value.get("dropout", 0.0), f"{field}.dropout", 0.0, 1.0)
    if dropout >= 1.0:
        raise ScenarioError(f"{field}.dropout", f"expected a probability below 1 (every update lost), got {dropout!r}")
    return {
        "rate": number(value.get("rate", 30.0), f"{field}.rate", high=MAX_SENSOR_RATE, above=0.0),
        "noise": number(value.get("noise", 0.0), f"{field}.noise", 0.0, MAX_SENSOR_NOISE),
        "latency": number(value.get("latency", 0.0), f"{field}.latency", 0.0, MAX_SENSOR_LATENCY),
        "dropout": dropout,
        "seed": integer(value.get("seed", 0), f"{field}.seed", 0, 2**32 - 1),
    }


def validate_recording(
    value: Any,
    field: str = "human.recording",
    body: dict[str, list[float]] | None = None,
    eye: list[float] | None = None,
) -> dict:
    """A recorded person (docs/scenarios.md), every default filled in, its file read: ``file`` a
    built-in clip (:data:`solver.recording.CLIPS`) or a CSV path whose columns follow ``body``'s
    joint names; ``start`` [s] in [0, ``MAX_DURATION``] (0); ``offset`` [m], where the recording's
    root (the pelvis) is at its first frame (``body``'s pelvis, else the origin); ``yaw`` [deg] in
    [−360, 360] (0); ``rate`` in (0, ``MAX_PLAYBACK_RATE``] (1); ``loop`` (false).

    Args:
        body: the validated ``human.body``, when the scenario has one.
        eye: the validated ``human.eye`` at the first frame, when known: the recorded head may
            not carry it beyond ±``WORKSPACE`` either.

    Raises:
        ScenarioError: an unknown key or a bad value, named (``human.recording.rate``); a file
            that cannot be read, a CSV without ``body`` or not matching it, or a recording that
            takes a joint beyond ±``WORKSPACE`` or stretches a part beyond ``MAX_PART_LENGTH``
            (``human.recording.file``).
    """
    checked_object(value, field, {"file"}, {"start", "offset", "yaw", "rate", "loop"})
    spec: dict[str, Any] = {
        "file": string(value["file"], f"{field}.file", 4096),
        "start": number(value.get("start", 0.0), f"{field}.start", 0.0, MAX_DURATION),
        "offset": position(value["offset"], f"{field}.offset") if "offset" in value else None,
        "yaw": number(value.get("yaw", 0.0), f"{field}.yaw", -360.0, 360.0),
        "rate": number(value.get("rate", 1.0), f"{field}.rate", high=MAX_PLAYBACK_RATE, above=0.0),
        "loop": value.get("loop", False),
    }
    if not isinstance(spec["loop"], bool):
        raise ScenarioError(f"{field}.loop", f"expected true or false, got {spec['loop']!r}")
    names = tuple(body) if body else None
    track = load_track(spec["file"], names, f"{field}.file")
    if spec["offset"] is None:  # where the body has the root, so that the first frame is the body's
        spec["offset"] = list((body or {}).get(track.names[track.root], (0.0, 0.0, 0.0)))
    _check_recorded_body(Recording.from_spec(spec, names, field), f"{field}.file", eye)
    return spec


def _check_recorded_body(recording: Recording, field: str, eye: list[float] | None) -> None:
    """Every frame of ``recording`` within ±``WORKSPACE``, the eyes too, and its parts at most
    ``MAX_PART_LENGTH`` long (between frames the joints move on straight lines, so the frames
    bound the rest)."""
    track = recording.track
    times, positions = track.times, recording.positions
    if eye is not None:
        eyes = np.asarray(eye) + positions[:, track.head] - positions[0, track.head]
        if np.abs(eyes).max() > WORKSPACE:
            raise ScenarioError(field, f"takes the eyes beyond ±{WORKSPACE:g} m")
    frame, joint = np.unravel_index(np.abs(positions).max(axis=2).argmax(), positions.shape[:2])
    if np.abs(positions[frame, joint]).max() > WORKSPACE:
        raise ScenarioError(
            field, f"takes {track.names[joint]} beyond ±{WORKSPACE:g} m (at t = {times[frame]:g} s of the recording)"
        )
    index = {name: i for i, name in enumerate(track.names)}
    for _, _, first, second in PARTS:
        if first != second and first in index and second in index:
            lengths = np.linalg.norm(positions[:, index[second]] - positions[:, index[first]], axis=1)
            frame = int(lengths.argmax())
            if lengths[frame] > MAX_PART_LENGTH:
                raise ScenarioError(
                    field,
                    f"{second} is {lengths[frame]:.3g} m from {first} at t = {times[frame]:g} s of the recording;"
                    f" a body part is at most {MAX_PART_LENGTH:g} m long",
                )


def validate_human(value: Any, field: str = "human") -> dict:
    """A scenario's ``human`` section (docs/scenarios.md), every default filled in.

    ``eye`` and ``gaze`` come together or not at all (no person); ``body``, ``radii``,
    ``motion``, ``recording`` and ``sensor`` need them. A recording replaces ``motion``; a
    recording file (CSV) needs ``body``, listed in the order of :data:`solver.person.JOINTS`
    (its columns follow it). The motion or the recording may not carry the eyes or a joint
    beyond ±``WORKSPACE``.

    Raises:
        ScenarioError: naming the offending key (``human.body.neck``, ``human.motion[0].to``, …).
    """
    (gaze_term,) = (cls for cls in TERM_CLASSES if cls.section == "human")
    person = set(PERSON_KEYS)
    section = dict(checked_object(value, field, set(), {*person, *(p.name for p in gaze_term.parameters)}))
    given = {key: section.pop(key) for key in person if key in section}
    values = gaze_term().validated(section)
    eye, gaze = given.get("eye"), given.get("gaze")
    if (eye is None) != (gaze is None):
        raise ScenarioError(f"{field}.eye" if eye is None else f"{field}.gaze", "is required with the other")
    if eye is None:
        for key in (key for key in PERSON_KEYS if key not in ("eye", "gaze")):
            if key in given:
                raise ScenarioError(f"{field}.{key}", f"needs {field}.eye and {field}.gaze (a person)")
        return values
    values["eye"], values["gaze"] = validate_gaze_pose(eye, gaze, field)
    if "recording" in given and "motion" in given:
        raise ScenarioError(f"{field}.recording", f"replaces motion: give {field}.recording or {field}.motion")
    if "body" in given:
        values["body"] = validate_body(given["body"], f"{field}.body")
    if "radii" in given:
        values["radii"] = validate_radii(given["radii"], f"{field}.radii")
    if "motion" in given:
        values["motion"] = validate_motion(given["motion"], f"{field}.motion")
        points, motion = np.array([values["eye"], *values.get("body", {}).values()]), Motion(tuple(values["motion"]))
        for i, entry in enumerate(values["motion"]):  # the offset is piecewise linear: its extremes are at the ends
            if np.abs(points + motion.offset(entry["to"])).max() > WORKSPACE:
                raise ScenarioError(f"{field}.motion[{i}].to", f"takes the person beyond ±{WORKSPACE:g} m")
    if "recording" in given:
        values["recording"] = validate_recording(
            given["recording"], f"{field}.recording", values.get("body"), values["eye"]
        )
        # The validated body lists its joints in JOINTS' order: a file's columns follow that order.
        if not values["recording"]["file"].startswith("mocap:") and list(given["body"]) != list(values["body"]):
            raise ScenarioError(
                f"{field}.body",
                f"a recording file's columns follow {field}.body: list its joints in the order {', '.join(JOINTS)}",
            )
    if "sensor" in given:
        values["sensor"] = validate_sensor(given["sensor"], f"{field}.sensor")
    return values


def validate_plant(value: Any, field: str = "plant") -> dict:
    """What the commands drive (docs/scenarios.md), every default filled in: ``kind`` one of
    :data:`PLANTS` (``kinematic``), ``servo`` one of :data:`SERVOS` (``position``), ``latency`` [s]
    in [0, ``MAX_PLANT_LATENCY``] (0), ``encoder_noise`` [rad] in [0, ``MAX_ENCODER_NOISE``] (0) and
    ``seed``, an integer in [0, 2³² − 1] (0).

    Raises:
        ScenarioError: an unknown key or a value out of range, named (``plant.latency``).
    """
    checked_object(value, field, set(), {"kind", "servo", "latency", "encoder_noise", "seed"})
    out: dict[str, Any] = {"kind": value.get("kind", "kinematic"), "servo": value.get("servo", "position")}
    for key, choices in (("kind", PLANTS), ("servo", SERVOS)):
        if out[key] not in choices:
            raise ScenarioError(f"{field}.{key}", f"expected one of {', '.join(choices)}, got {out[key]!r}")
    out["latency"] = number(value.get("latency", 0.0), f"{field}.latency", 0.0, MAX_PLANT_LATENCY)
    out["encoder_noise"] = number(value.get("encoder_noise", 0.0), f"{field}.encoder_noise", 0.0, MAX_ENCODER_NOISE)
    out["seed"] = integer(value.get("seed", 0), f"{field}.seed", 0, 2**32 - 1)
    return out


def validate(data: Any) -> Scenario:
    """Checks a scenario and fills in every default.

    Raises:
        ScenarioError: naming the offending key (``collision.d_s``, ``q0[3]``, …).
    """
    data = checked_object(data, "", {"name", "q0", "trajectory"}, TOP_LEVEL)
    name = string(data["name"], "name")
    description = string(data.get("description", ""), "description", empty=True)
    robot_name = data.get("robot", "baxter_right")
    try:
        robot = load_robot(robot_name if isinstance(robot_name, str) else repr(robot_name))
    except ModelError as error:
        raise ScenarioError("robot", str(error)) from None
    q0 = vector(data["q0"], robot.nv, "q0")
    for i, (value, low, high) in enumerate(zip(q0, robot.q_min, robot.q_max)):
        if not low <= value <= high:
            raise ScenarioError(
                f"q0[{i}]", f"{robot.joint_names[i]}={value} is outside its limits [{low:.4g}, {high:.4g}]"
            )
    out: dict[str, Any] = {
        "name": name,
        "description": description,
        "robot": robot.name,
        "q0": q0,
        "dt": number(data.get("dt", 0.01), "dt", high=1.0, above=0.0),
        "trajectory": validate_trajectory(data["trajectory"], len(robot.ee_frames)),
        "obstacles": validate_obstacles(data.get("obstacles", [])),
        "plant": validate_plant(data.get("plant", {})),
    }
    for cls in TERM_CLASSES:
        term = cls()
        if not cls.section:
            out.update(term.validated({k: data[k] for k in ("q_weight",) if k in data}))
            continue
        section = data.get(cls.section, {})
        if cls.section == "human":
            out["human"] = validate_human(section)
            continue
        out[cls.section] = term.validated(section)
    return Scenario(out, robot)


def read(source: str | Path) -> Scenario:
    """Loads and checks a scenario: a file path, ``-`` for standard input, or a shipped name."""
    if str(source) == "-":
        text = sys.stdin.read()
    else:
        text = read_text(file_or_shipped(source, "scenarios"), "scenario")
    return validate(parse_json(text))


def shipped() -> list[str]:
    """Names of the scenarios shipped in the package's ``assets/scenarios/``."""
    return sorted(p.name.removesuffix(".json") for p in SCENARIOS.iterdir() if p.name.endswith(".json"))
