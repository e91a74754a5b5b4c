"""The core's parameters against the Python terms' declarations, which declare every parameter:
the same names, the same defaults, the same ranges and rules (an independent implementation in
C++, core/controller.cpp's check)."""

import math

import pytest

from solver import compiled
from solver.controller import Controller
from solver.errors import ScenarioError
from solver.robots import load_robot
from solver.terms import TERM_CLASSES

pytestmark = pytest.mark.skipif(not compiled.available(), reason="the compiled core is not built")
DECLARED = [(cls, p) for cls in TERM_CLASSES for p in cls.parameters]


def core_fields(section):
    return getattr(compiled._core.Parameters(), compiled._core.SECTIONS[section])


def test_the_core_mirrors_every_built_in_term_in_its_order():
    assert list(compiled._core.SECTIONS) == [cls.section for cls in TERM_CLASSES]


@pytest.mark.parametrize("cls, parameter", DECLARED, ids=[f"{c.section}.{p.name}" for c, p in DECLARED])
def test_the_core_has_every_parameter_with_its_default(cls, parameter):
    value = getattr(core_fields(cls.section), parameter.name)
    if parameter.kind == "vector":
        assert list(value) == pytest.approx(parameter.default)
    else:
        assert value == parameter.default


def candidates(parameter):
    """Values at, inside and beyond each end of the declared range, and the non-finite ones."""
    values = [math.nan, math.inf, -math.inf]
    for end, outward in ((parameter.low, -1), (parameter.high, 1)):
        step = 1e-3 * max(1.0, abs(end))
        values += [end, end + outward * step, end - outward * step]
    return values


def accepted_by_python(cls, name, value):
    try:
        cls().validated({name: value})
        return True, ""
    except ScenarioError as error:
        return False, str(error)


def accepted_by_core(cls, name, value):
    parameters = compiled._core.Parameters()
    setattr(getattr(parameters, compiled._core.SECTIONS[cls.section]), name, value)
    try:
        compiled._core.check(parameters)
        return True, ""
    except ValueError as error:
        return False, str(error)


NUMBERS = [(c, p) for c, p in DECLARED if p.kind in ("float", "vector")]


@pytest.mark.parametrize("cls, parameter", NUMBERS, ids=[f"{c.section}.{p.name}" for c, p in NUMBERS])
def test_the_core_accepts_exactly_the_declared_range(cls, parameter):
    field = f"{cls.section}.{parameter.name}" if cls.section else parameter.name
    for value in candidates(parameter):
        given = [value] * parameter.length if parameter.kind == "vector" else value
        python, python_message = accepted_by_python(cls, parameter.name, given)
        core, message = accepted_by_core(cls, parameter.name, given)
        assert python == core, f"{field} = {value}: Python {'accepts' if python else 'rejects'}, the core not"
        assert message.split(":")[0] == python_message.split(":")[0], (message, python_message)


CHOICES = [(c, p) for c, p in DECLARED if p.kind in ("choice", "bool")]


@pytest.mark.parametrize("cls, parameter", CHOICES, ids=[f"{c.section}.{p.name}" for c, p in CHOICES])
def test_the_core_takes_every_declared_choice(cls, parameter):
    for choice in parameter.choices or (False, True):
        parameters = compiled._core.Parameters()
        fields = getattr(parameters, compiled._core.SECTIONS[cls.section])
        setattr(fields, parameter.name, choice)
        assert getattr(fields, parameter.name) == choice
        compiled._core.check(parameters)


def test_a_choice_the_core_does_not_know_is_refused_by_name():
    with pytest.raises(ValueError, match="human.model"):
        core_fields("human").model = "sphere"
    with pytest.raises(AttributeError):
        core_fields("human").colour = 1.0


def test_a_value_only_python_knows_keeps_the_period_in_python():
    controller = Controller(load_robot("baxter_right"))
    human = controller.terms["human"]
    human.settings.values = human.values | {"model": "sphere"}  # a choice added to the term in Python only
    with pytest.raises(ValueError, match="human.model"):
        compiled.core_parameters(controller.terms)
    assert not controller.compiled._configured(controller.terms)
