"""The simulated tracker of an offline run: what the controller gets of the true person
(the ``human.sensor`` section of a scenario, docs/scenarios.md).

The tracker samples the person at ``rate``; sample ``k`` arrives at ``k/rate`` and describes
the person ``latency`` earlier, each coordinate with Gaussian noise of σ ``noise``; an update
is lost with probability ``dropout``. Everything comes from one ``numpy.random.default_rng(seed)``,
so a run is the same every time.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from solver.errors import ScenarioError
from solver.person import JOINTS

# The keys of a ``human.sensor`` section: rate [Hz], noise [m], latency [s], dropout, seed.
KEYS = ("rate", "noise", "latency", "dropout", "seed")
# Slack on a sample's arrival time [s], so that a period ending at k/rate computed another way
# (the sum of k periods, say) still gets sample k.
_EPS = 1e-9


class Sensor:
    """A seeded tracker of the person's joints.

    Args:
        spec: a validated ``human.sensor`` section: ``rate`` [Hz] > 0, ``noise`` [m] ≥ 0,
            ``latency`` [s] ≥ 0, ``dropout`` in [0, 1), ``seed`` an integer ≥ 0, every key
            present (:func:`solver.scenario.validate_sensor` fills the defaults in).

    Raises:
        ScenarioError: naming the key, for a key missing or a value out of its range.
    """

    def __init__(self, spec: dict):
        for key in KEYS:
            if key not in spec:
                raise ScenarioError(f"human.sensor.{key}", "missing")
        values = spec
        self.rate = _number("rate", values["rate"], 0.0, math.inf, low_open=True)
        self.noise = _number("noise", values["noise"], 0.0, math.inf)
        self.latency = _number("latency", values["latency"], 0.0, math.inf)
        self.dropout = _number("dropout", values["dropout"], 0.0, 1.0, high_open=True)
        seed = values["seed"]
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ScenarioError("human.sensor.seed", f"must be an integer ≥ 0 (got {seed!r})")
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)
        self._next = 0  # the next sample to deliver

    def updates(
        self, t: float, truth: Callable[[float], dict[str, np.ndarray]]
    ) -> list[tuple[float, dict[str, np.ndarray]]]:
        """The updates that arrive in the control period ending at time ``t`` [s].

        Args:
            t: the end of the period [s]; every sample ``k`` with ``k/rate ≤ t`` not delivered
                yet arrives now.
            truth: the true person at a time [s]: joint name → (3,) position [m].

        Returns:
            (the time the update describes, ``k/rate − latency`` [s]; joint → (3,) measured
            position [m]) for each sample not lost, oldest first.
        """
        delivered = []
        while self._next / self.rate <= t + _EPS:
            described = self._next / self.rate - self.latency
            self._next += 1
            joints = truth(described)
            names = [name for name in JOINTS if name in joints]
            # Both draws happen for every sample, lost or not: the noise of a sample does not
            # depend on the dropout.
            lost = self._rng.random() < self.dropout
            noise = self._rng.normal(0.0, self.noise, (len(names), 3))
            if not lost:
                delivered.append(
                    (described, {name: np.asarray(joints[name], float) + e for name, e in zip(names, noise)})
                )
        return delivered


def _number(key: str, value, low: float, high: float, low_open: bool = False, high_open: bool = False) -> float:
    """``value`` as a float within [low, high] (open where asked), or a ScenarioError naming ``key``."""
    field = f"human.sensor.{key}"
    if isinstance(value, bool) or not isinstance(value, int | float | np.number) or not math.isfinite(value):
        raise ScenarioError(field, f"must be a finite number (got {value!r})")
    value = float(value)
    if value < low or (low_open and value == low) or value > high or (high_open and value == high):
        interval = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        raise ScenarioError(field, f"must be in {interval} (got {value:g})")
    return value
