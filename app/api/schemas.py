"""Pydantic models of the API's bodies, the tuning ones built from the terms' parameters.

Finite numbers only, ranges from each :class:`solver.params.Parameter`, unknown keys
rejected: FastAPI answers 422 naming the field. Rules across fields (``d_s < d_i``) are
the terms' own and come back from the session as :class:`solver.errors.ScenarioError`.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictBool, create_model

from solver.params import Parameter
from solver.person import JOINTS, RADII
from solver.robots import BUILT_IN
from solver.scenario import (
    MAX_BOX_SIZE,
    MAX_DIRECTION,
    MAX_DURATION,
    MAX_OBSTACLE_RADIUS,
    MAX_RADIUS,
    MAX_SPEED,
    TOP_LEVEL,
    WORKSPACE,
)
from solver.terms import TERM_CLASSES

Finite = Annotated[float, Field(allow_inf_nan=False)]
Coordinate = Annotated[float, Field(ge=-WORKSPACE, le=WORKSPACE, allow_inf_nan=False)]
Vector3 = Annotated[list[Coordinate], Field(min_length=3, max_length=3)]
Velocity = Annotated[
    list[Annotated[float, Field(ge=-MAX_SPEED, le=MAX_SPEED, allow_inf_nan=False)]], Field(min_length=3, max_length=3)
]
Direction = Annotated[
    list[Annotated[float, Field(ge=-MAX_DIRECTION, le=MAX_DIRECTION, allow_inf_nan=False)]],
    Field(min_length=3, max_length=3),
]
ObstacleRadius = Annotated[float, Field(gt=0, le=MAX_OBSTACLE_RADIUS, allow_inf_nan=False)]
Edge = Annotated[float, Field(gt=0, le=MAX_BOX_SIZE, allow_inf_nan=False)]
Quaternion = Annotated[
    list[Annotated[float, Field(ge=-1.01, le=1.01, allow_inf_nan=False)]], Field(min_length=4, max_length=4)
]
ObstacleId = Annotated[str, Field(min_length=1, max_length=64)]
Joints = Annotated[
    dict[Literal[JOINTS], Vector3],
    Field(description="the person's joints [m], each optional: " + ", ".join(JOINTS)),
]
Radii = Annotated[
    dict[Literal[tuple(RADII)], Annotated[float, Field(gt=0, le=MAX_RADIUS, allow_inf_nan=False)]],
    Field(
        description="radius overrides of the body's parts [m], each optional (defaults: "
        + ", ".join(f"{k} {v}" for k, v in RADII.items())
        + ")"
    ),
]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


def _annotation(parameter: Parameter) -> Any:
    if parameter.kind == "bool":
        return StrictBool
    if parameter.kind == "choice":
        return Literal[parameter.choices]
    number = Annotated[float, Field(ge=parameter.low, le=parameter.high, allow_inf_nan=False)]
    if parameter.kind == "vector":
        return Annotated[list[number], Field(min_length=parameter.length, max_length=parameter.length)]
    return number


def _section_model(term_class) -> type[BaseModel]:
    fields = {p.name: (_annotation(p) | None, Field(None, description=p.doc)) for p in term_class.parameters}
    name = "".join(part.title() for part in term_class.section.split("_")) + "Params"
    return create_model(name, __base__=Strict, __doc__=term_class.doc, **fields)


def _params_fields() -> dict[str, Any]:
    """Every section of the tuning parameters, and the top-level ones (``q_weight``), all optional."""
    fields: dict[str, Any] = {}
    for term_class in TERM_CLASSES:
        if term_class.section:
            fields[term_class.section] = (_section_model(term_class) | None, Field(None, description=term_class.doc))
        else:
            fields.update(
                {p.name: (_annotation(p) | None, Field(None, description=p.doc)) for p in term_class.parameters}
            )
    return fields


ParamsPatch = create_model("ParamsPatch", __base__=Strict, **_params_fields())


class Sphere(Strict):
    id: ObstacleId | None = None
    shape: Literal["sphere"]
    center: Vector3
    radius: ObstacleRadius
    velocity: Velocity | None = None


class Box(Strict):
    id: ObstacleId | None = None
    shape: Literal["box"]
    center: Vector3
    size: Annotated[list[Edge], Field(min_length=3, max_length=3)]
    orientation: Quaternion | None = None
    velocity: Velocity | None = None


class Capsule(Strict):
    id: ObstacleId | None = None
    shape: Literal["capsule"]
    a: Vector3
    b: Vector3
    radius: ObstacleRadius
    velocity: Velocity | None = None


ObstacleBody = Annotated[Sphere | Box | Capsule, Field(discriminator="shape")]


class HumanBody(Strict):
    eye: Vector3 = Field(description="G1, the eyes [m]")
    gaze: Direction = Field(description="G2 − G1, the gaze direction (non-zero)")
    body: Joints | None = Field(None, description="the person's joints [m]; absent: the person is the head sphere")
    radii: Radii | None = None
    timeout: Annotated[float, Field(gt=0, le=3600, allow_inf_nan=False)] | None = Field(
        None,
        description="[s] how long this data holds: older, the gaze term is off and the whole last known body "
        "is an obstacle until fresh data comes; absent: it never goes stale",
    )
    t: Annotated[float, Field(allow_inf_nan=False)] | None = Field(
        None,
        description="[s] when the data describes the person, on the tracker's clock (Unix time: its latency is "
        "compensated; another clock: its offset is learnt); absent: when it is received",
    )


class ControlBody(Strict):
    action: Literal["play", "pause", "reset", "step"]
    loop_mode: Literal["back_and_forth", "once"] | None = None


class PlantBody(Strict):
    kind: Literal["kinematic", "mujoco"]


class ScenarioName(Strict):
    name: Annotated[str, Field(min_length=1, max_length=128, pattern=r"^[A-Za-z0-9_.-]+$")]


class TuneBody(Strict):
    trials: Annotated[int, Field(ge=1, le=500, description="trials of the study (8 per batch)")] = 40


class Created(BaseModel):
    id: str


def _scenario_model() -> type[BaseModel]:
    """A scenario (docs/scenarios.md) as a schema, for the docs and for fuzzing; ``scenario.validate`` decides."""
    number = Annotated[float, Field(allow_inf_nan=False)]
    goal = Annotated[
        dict[Literal["offset", "position", "orientation"], list[number]],
        Field(description="{'offset': [dx, dy, dz]} or {'position': [x, y, z], 'orientation': [w, x, y, z]}"),
    ]
    duration = Annotated[float, Field(gt=0, le=MAX_DURATION, allow_inf_nan=False)]
    waypoint = create_model("Waypoint", __base__=Strict, goal=(goal, ...), duration=(duration, ...))
    trajectory = create_model(
        "ScenarioTrajectory",
        __base__=Strict,
        duration=(duration | None, None),
        goal=(goal | None, None),
        waypoints=(list[waypoint] | None, Field(None, min_length=1)),
    )
    (gaze_term,) = (c for c in TERM_CLASSES if c.section == "human")
    motion = create_model(
        "MotionEntry",
        __base__=Strict,
        __doc__="the person moves at velocity [m/s] from `from` to `to` [s]; entries do not overlap",
        **{"from": (Annotated[float, Field(ge=0, le=MAX_DURATION, allow_inf_nan=False)], ...)},
        to=(duration, ...),
        velocity=(Velocity, ...),
    )
    human = create_model(
        "ScenarioHuman",
        __base__=Strict,
        eye=(Vector3 | None, None),
        gaze=(Direction | None, None),
        body=(Joints | None, None),
        radii=(Radii | None, None),
        motion=(list[motion] | None, None),
        **{p.name: (_annotation(p) | None, Field(None, description=p.doc)) for p in gaze_term.parameters},
    )
    fields: dict[str, Any] = {
        "name": (Annotated[str, Field(min_length=1, max_length=128)], ...),
        "description": (str | None, None),
        "robot": (Literal[tuple(BUILT_IN)] | None, None),
        "q0": (Annotated[list[number], Field(min_length=1, max_length=16)], ...),
        "dt": (Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] | None, None),
        "trajectory": (trajectory, ...),
        "obstacles": (list[ObstacleBody] | None, None),
        "human": (human | None, None),
    }
    fields.update({k: v for k, v in _params_fields().items() if k not in fields})
    for key in TOP_LEVEL - fields.keys():  # nothing the scenario validation knows is left out
        fields[key] = (Any, None)
    return create_model("Scenario", __base__=Strict, **fields)


def without_none(model: BaseModel) -> dict:
    """The body's fields that were given (None means 'not given' for a PATCH)."""
    return model.model_dump(exclude_none=True)


ScenarioModel = _scenario_model()


def scenario_body_schema() -> dict[str, Any]:
    """The JSON schema of ``POST /api/scenario`` and ``/api/run``: a shipped name or a whole scenario.

    Self-contained (its ``$ref``s inlined), to sit in the OpenAPI description as is. An optional
    key is absent or has a value: a scenario has no null (the models' ``None`` means "absent").
    """
    schema = {
        "anyOf": [ScenarioName.model_json_schema(), ScenarioModel.model_json_schema()],
        "description": "{'name': a shipped scenario} or a scenario (docs/scenarios.md)",
    }
    return _without_null(_inline(schema, {}))


def _without_null(node: Any) -> Any:
    """``node`` with every ``null`` alternative and ``null`` default removed."""
    if isinstance(node, list):
        return [_without_null(v) for v in node]
    if not isinstance(node, dict):
        return node
    node = {k: _without_null(v) for k, v in node.items() if not (k == "default" and v is None)}
    if "anyOf" in node:
        alternatives = [a for a in node["anyOf"] if a != {"type": "null"}]
        if len(alternatives) == 1:
            rest = {k: v for k, v in node.items() if k != "anyOf"}
            return {**alternatives[0], **rest}
        node["anyOf"] = alternatives
    return node


def _inline(node: Any, defs: dict[str, Any]) -> Any:
    if isinstance(node, dict):
        defs = {**defs, **node.get("$defs", {})}
        if "$ref" in node:
            return _inline(defs[node["$ref"].rsplit("/", 1)[-1]], defs)
        # a discriminator's mapping points into $defs, gone once inlined; oneOf says the same
        return {k: _inline(v, defs) for k, v in node.items() if k not in ("$defs", "discriminator")}
    if isinstance(node, list):
        return [_inline(v, defs) for v in node]
    return node


def depth(value: Any, limit: int) -> int:
    """How deeply ``value`` nests lists and objects, counting no further than ``limit + 1``."""
    if limit < 0 or not isinstance(value, (dict, list)):
        return 0
    children = value.values() if isinstance(value, dict) else value
    return 1 + max((depth(v, limit - 1) for v in children), default=0)
