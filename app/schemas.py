"""Pydantic models of the API's bodies, the tuning ones built from the terms' parameters.

Finite numbers only, ranges from each :class:`solver.params.Parameter`, unknown keys
rejected: FastAPI answers 422 naming the field. Rules across fields (``d_s < d_i``) are
the terms' own and come back from the session as :class:`solver.errors.ScenarioError`.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictBool, create_model

from solver.params import Parameter
from solver.terms import TERM_CLASSES

Finite = Annotated[float, Field(allow_inf_nan=False)]
Vector3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]
Positive = Annotated[float, Field(gt=0, le=20, allow_inf_nan=False)]
Quaternion = Annotated[list[Finite], Field(min_length=4, max_length=4)]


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


def _params_patch_model() -> type[BaseModel]:
    fields: dict[str, Any] = {}
    for term_class in TERM_CLASSES:
        if term_class.section:
            fields[term_class.section] = (_section_model(term_class) | None, Field(None, description=term_class.doc))
        else:
            fields.update(
                {p.name: (_annotation(p) | None, Field(None, description=p.doc)) for p in term_class.parameters}
            )
    return create_model("ParamsPatch", __base__=Strict, **fields)


ParamsPatch = _params_patch_model()


class Sphere(Strict):
    id: Annotated[str, Field(min_length=1, max_length=64)] | None = None
    shape: Literal["sphere"]
    center: Vector3
    radius: Positive
    velocity: Vector3 | None = None


class Box(Strict):
    id: Annotated[str, Field(min_length=1, max_length=64)] | None = None
    shape: Literal["box"]
    center: Vector3
    size: Annotated[list[Positive], Field(min_length=3, max_length=3)]
    orientation: Quaternion | None = None
    velocity: Vector3 | None = None


class Capsule(Strict):
    id: Annotated[str, Field(min_length=1, max_length=64)] | None = None
    shape: Literal["capsule"]
    a: Vector3
    b: Vector3
    radius: Positive
    velocity: Vector3 | None = None


ObstacleBody = Annotated[Sphere | Box | Capsule, Field(discriminator="shape")]


class HumanBody(Strict):
    eye: Vector3 = Field(description="G1, the eyes [m]")
    gaze: Vector3 = Field(description="G2 − G1, the gaze direction (non-zero)")


class ControlBody(Strict):
    action: Literal["play", "pause", "reset", "step"]
    loop_mode: Literal["back_and_forth", "once"] | None = None


class ScenarioName(Strict):
    name: Annotated[str, Field(min_length=1, max_length=128, pattern=r"^[A-Za-z0-9_.-]+$")]


class Created(BaseModel):
    id: str


def without_none(model: BaseModel) -> dict:
    """The body's fields that were given (None means 'not given' for a PATCH)."""
    return model.model_dump(exclude_none=True)
