"""The person of an offline run: who is really there (still, ``motion`` or a ``recording``) and
what the controller sees of them (through ``human.sensor`` and the estimate, docs/method.md
§10.2), so that a result can measure against the true person what the controller did with the
estimate (docs/scenarios.md).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from solver.estimate import PersonEstimate
from solver.person import Body, Motion
from solver.recording import Recording
from solver.scenario import Scenario
from solver.sensor import Sensor
from solver.terms.base import Human


def human_of(scenario: Scenario, t: float = 0.0) -> Human | None:
    """The scenario's person at time ``t`` [s] when they stand still or follow ``motion``: moved
    by it so far, with the motion's velocity as the measured one (none measured without motion)."""
    h = scenario.data["human"]
    if "eye" not in h:
        return None
    body = Body.from_dict(h.get("body", {}), h.get("radii")) if "body" in h or "radii" in h else None
    human = Human(np.array(h["eye"]), np.array(h["gaze"]), body)
    motion = motion_of(scenario)
    if motion is None:
        return human
    return replace(human.moved(motion.offset(t)), velocity=motion.velocity(t))


def motion_of(scenario: Scenario) -> Motion | None:
    """How the scenario's person moves, or None: they stand still, their velocity not measured."""
    h = scenario.data["human"]
    return Motion(tuple(h["motion"])) if "motion" in h else None


def sensed(scenario: Scenario) -> bool:
    """Whether the scenario's person is recorded or seen through a sensor: then the run's periods
    loop in Python (the controller's person changes shape between periods) and the result adds
    the estimated and true speeds."""
    h = scenario.data["human"]
    return "recording" in h or "sensor" in h


class OfflinePerson:
    """The true person of a run and the one its controller sees, period by period.

    Args:
        scenario: a validated scenario with a person (``human.eye``).
    """

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        h = scenario.data["human"]
        self.radii = h.get("radii")
        self.recording = Recording.from_spec(h["recording"], list(h.get("body", {}))) if "recording" in h else None
        self.sensor = Sensor(h["sensor"]) if "sensor" in h else None
        self.estimate = PersonEstimate(noise=self.sensor.noise) if self.sensor else None

    def true(self, t: float) -> Human:
        """Who is really there at ``t`` [s], with their true velocities when they move."""
        if self.recording is None:
            return human_of(self.scenario, t)
        h = self.scenario.data["human"]
        eye, gaze = self.recording.gaze_pose(t, np.array(h["eye"]), np.array(h["gaze"]))
        body = Body(self.recording.joints(t), Body.from_dict({}, self.radii).radii, self.recording.velocities(t))
        return Human(eye, gaze, body)

    def seen(self, t: float, truth: Human) -> Human:
        """What the controller sees at ``t`` [s] of ``truth`` (the person then): the truth itself
        without a sensor; else the estimate from the sensor's updates so far, predicted to ``t``
        (before the first update, the person where they start, their speed not measured)."""
        if self.sensor is None:
            return truth
        for described, joints in self.sensor.updates(t, lambda s: self.true(s).figure().joints):
            self.estimate.update(described, joints)
        estimate = self.estimate.predict(t)
        if estimate is None:
            first = self.true(0.0).figure()
            return Human(truth.eye, truth.gaze, Body(first.joints, first.radii))
        head = truth.figure().joints["head"]
        return estimate.human(truth.eye, truth.gaze, self.radii, head)
