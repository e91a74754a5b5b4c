"""What a trial is judged on: the metrics of a run, their summary over the scenarios, and the
spec's objectives, score and constraints, checked field by field."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from solver.errors import ScenarioError
from solver.params import number
from solver.scenario import checked_object


@dataclass(frozen=True)
class Metric:
    """A number measured on every run, and how it is summarised over a study's scenarios.

    Attributes:
        name: key in the trial's metrics.
        direction: ``maximize`` or ``minimize``: which way is better.
        aggregate: ``mean``, ``min``, ``max`` or ``sum`` over the scenarios.
        needs: ``human`` or ``obstacles`` when only such scenarios measure it.
        doc: one line, with the unit.
    """

    name: str
    direction: str
    aggregate: str
    doc: str
    needs: str = ""


METRICS = {
    m.name: m
    for m in (
        Metric("mean_manipulability", "maximize", "mean", "mean normalised manipulability m/m_max over the run"),
        Metric("min_manipulability", "maximize", "min", "lowest normalised manipulability m/m_max in the run"),
        Metric("mean_gaze_distance", "minimize", "mean", "mean distance from the EE to the gaze [m]", "human"),
        Metric("max_deviation", "minimize", "max", "largest distance from the EE to the path [m]"),
        Metric("final_error", "minimize", "max", "distance from the EE to the goal at T_f [m]"),
        Metric(
            "min_obstacle_distance", "maximize", "min", "smallest robot-obstacle distance in the run [m]", "obstacles"
        ),
        Metric("fallbacks", "minimize", "sum", "periods where the controller fell back (docs/method.md §12)"),
    )
}


SIGNIFICANT_DIGITS = 9


def metrics_of(result: dict[str, Any]) -> dict[str, float | None]:
    """The metrics of one run's result (docs/scenarios.md); ``None`` where the scenario cannot measure one.

    Rounded to ``SIGNIFICANT_DIGITS``: a last-bit difference (another BLAS, a reordered sum
    in the controller) would otherwise change which trials the sampler keeps, and the whole
    study after them.
    """
    summary = result["summary"]
    values = {
        "mean_manipulability": summary["mean_manipulability_normalized"],
        "min_manipulability": min(result["manipulability_normalized"]),
        "mean_gaze_distance": summary["mean_gaze_distance"],
        "max_deviation": summary["max_position_error"],
        "final_error": summary["final_position_error"],
        "min_obstacle_distance": summary["min_obstacle_distance"],
        "fallbacks": summary["fallbacks"],
    }
    return {k: None if v is None else float(f"{v:.{SIGNIFICANT_DIGITS}g}") for k, v in values.items()}


def aggregate(per_scenario: list[dict[str, float | None]]) -> dict[str, float | None]:
    """Each metric summarised over the scenarios its way (``Metric.aggregate``), skipping ``None``."""
    out: dict[str, float | None] = {}
    for name, metric in METRICS.items():
        values = [m[name] for m in per_scenario if m.get(name) is not None]
        if not values:
            out[name] = None
        elif metric.aggregate == "mean":
            out[name] = float(np.mean(values))
        elif metric.aggregate == "min":
            out[name] = float(min(values))
        elif metric.aggregate == "max":
            out[name] = float(max(values))
        else:
            out[name] = float(sum(values))
    return out


def score_of(metrics: dict[str, float | None], weights: dict[str, float]) -> float:
    """Σ weight × metric, with minimised metrics counted negatively (higher is better)."""
    total = 0.0
    for name, weight in weights.items():
        value = metrics.get(name)
        if value is not None and weight:
            total += weight * (value if METRICS[name].direction == "maximize" else -value)
    return total


@dataclass(frozen=True)
class Constraint:
    """``metric ≤ bound`` (kind ``max``) or ``metric ≥ bound`` (kind ``min``)."""

    metric: str
    kind: str
    bound: float

    @property
    def key(self) -> str:
        return f"{self.metric}_{self.kind}"

    @property
    def final_once_broken(self) -> bool:
        """Whether breaking it on some scenarios means breaking it on all (a max only grows, a min only falls)."""
        agg = METRICS[self.metric].aggregate
        return (self.kind == "max" and agg in ("max", "sum")) or (self.kind == "min" and agg == "min")

    def violation(self, metrics: dict[str, float | None]) -> float:
        """Zero or less when satisfied (Optuna's convention)."""
        value = metrics[self.metric]
        if value is None:
            return 0.0
        return value - self.bound if self.kind == "max" else self.bound - value

    def to_json(self) -> dict:
        return {"metric": self.metric, self.kind: self.bound}


def _metric_name(value: Any, field: str) -> str:
    if value not in METRICS:
        raise ScenarioError(field, f"expected one of {', '.join(METRICS)}, got {value!r}")
    return value


def validate_objectives(value: Any) -> list[str]:
    """``objectives``: metric names (or ``{"metric", "direction"}``, direction as in METRICS)."""
    if not isinstance(value, list) or not value:
        raise ScenarioError("objectives", f"expected a non-empty list of metrics, got {value!r}")
    out = []
    for i, entry in enumerate(value):
        where = f"objectives[{i}]"
        if isinstance(entry, dict):
            checked_object(entry, where, {"metric"}, {"direction"})
            name = _metric_name(entry["metric"], f"{where}.metric")
            direction = entry.get("direction", METRICS[name].direction)
            if direction != METRICS[name].direction:
                raise ScenarioError(
                    f"{where}.direction", f"{name} is always to {METRICS[name].direction}, got {direction!r}"
                )
        else:
            name = _metric_name(entry, where)
        if name in out:
            raise ScenarioError(where, f"{name} is listed twice")
        out.append(name)
    return out


def validate_score(value: Any) -> dict[str, float]:
    """``score``: non-negative weights by metric; the score is Σ weight × metric, signed so higher is better."""
    if not isinstance(value, dict) or not value:
        raise ScenarioError("score", f"expected an object of weights by metric, got {value!r}")
    weights = {}
    for name, weight in value.items():
        _metric_name(name, f"score.{name}")
        weights[name] = number(weight, f"score.{name}", 0.0, 1e12)
    if not any(weights.values()):
        raise ScenarioError("score", "needs at least one positive weight")
    return weights


def validate_constraints(value: Any) -> list[Constraint]:
    """``constraints``: ``[{"metric": "fallbacks", "max": 0}, {"metric": …, "min": …}]``."""
    if not isinstance(value, list):
        raise ScenarioError("constraints", f"expected a list, got {value!r}")
    out = []
    for i, entry in enumerate(value):
        where = f"constraints[{i}]"
        checked_object(entry, where, {"metric"}, {"max", "min"})
        name = _metric_name(entry["metric"], f"{where}.metric")
        kinds = [k for k in ("max", "min") if k in entry]
        if len(kinds) != 1:
            raise ScenarioError(where, "expected exactly one of max, min")
        out.append(Constraint(name, kinds[0], number(entry[kinds[0]], f"{where}.{kinds[0]}")))
    return out
