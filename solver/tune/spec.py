"""Tuning specs: what a study runs, searches and optimises, checked field by field.

A spec names the scenarios of a study (:mod:`solver.tune.family`), the settings to search
and their ranges (:mod:`solver.tune.search`), and the objectives (:mod:`solver.tune.objectives`):
a Pareto study over several metrics, or one weighted score, and the constraints a trial must
meet; then the sampler, the pruner and the batch size.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from solver import scenario as scenarios
from solver.errors import ScenarioError
from solver.files import file_or_shipped, parse_json, read_text
from solver.params import integer, string
from solver.tune.family import reference_of, validate_scenarios
from solver.tune.objectives import (
    METRICS,
    Constraint,
    score_of,
    validate_constraints,
    validate_objectives,
    validate_score,
)
from solver.tune.search import DEFAULT_SEARCH, SearchParam, apply_settings, validate_search

TOP_LEVEL = {
    "name",
    "description",
    "scenarios",
    "search",
    "fixed",
    "objectives",
    "score",
    "constraints",
    "sampler",
    "pruner",
    "batch",
    "trials",
}
MAX_TRIALS = 100_000


@dataclass
class TuneSpec:
    """A validated tuning spec.

    Attributes:
        name: the study's name (its key in the storage).
        scenarios: every scenario the study runs, as validated scenario data.
        reference: the scenario the best settings are written into.
        search: the searched settings.
        fixed: sections merged into every scenario before a trial's settings.
        objectives: metric names of a Pareto study (empty with ``score``).
        score: weights by metric of a single-objective study, or None.
        constraints: conditions a trial must meet to count as feasible.
        sampler: ``{"name", "seed", "population"}``.
        pruner: ``{"name", "startup_trials", "warmup_steps"}``.
        batch: trials asked, run and told together; fixed so results do not depend on the workers.
        trials: trials to run when the caller does not say.
    """

    name: str
    scenarios: list[dict]
    reference: dict
    search: list[SearchParam]
    fixed: dict[str, Any] = field(default_factory=dict)
    objectives: list[str] = field(default_factory=list)
    score: dict[str, float] | None = None
    constraints: list[Constraint] = field(default_factory=list)
    sampler: dict[str, Any] = field(default_factory=dict)
    pruner: dict[str, Any] = field(default_factory=dict)
    batch: int = 16
    trials: int = 100
    description: str = ""

    @property
    def directions(self) -> list[str]:
        if self.score is not None:
            return ["maximize"]
        return [METRICS[m].direction for m in self.objectives]

    @property
    def value_names(self) -> list[str]:
        """What each of a trial's values is: the objectives, or ``score``."""
        return ["score"] if self.score is not None else list(self.objectives)

    def values_of(self, metrics: dict[str, float | None]) -> list[float]:
        """A trial's objective values from its aggregated metrics."""
        if self.score is not None:
            return [score_of(metrics, self.score)]
        return [metrics[m] for m in self.objectives]

    def identity(self) -> dict[str, Any]:
        """What makes two runs the same study: resuming checks it (sampler, batch and trials may change)."""
        return {
            "scenarios": self.scenarios,
            "search": {p.key: p.to_json() for p in self.search},
            "fixed": self.fixed,
            "objectives": self.objectives,
            "score": self.score,
            "constraints": [c.to_json() for c in self.constraints],
        }

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "description": self.description,
            **self.identity(),
            "sampler": self.sampler,
            "pruner": self.pruner,
            "batch": self.batch,
            "trials": self.trials,
        }


def _sampler(value: Any, multi: bool) -> dict[str, Any]:
    scenarios.checked_object(value, "sampler", set(), {"name", "seed", "population"})
    name = value.get("name", "nsga2" if multi else "tpe")
    if name not in ("nsga2", "tpe", "random"):
        raise ScenarioError("sampler.name", f"expected one of nsga2, tpe, random, got {name!r}")
    out = {"name": name, "seed": integer(value.get("seed", 0), "sampler.seed", 0, 2**31 - 1)}
    if "population" in value and name != "nsga2":
        raise ScenarioError("sampler.population", f"only the nsga2 sampler has a population (sampler is {name})")
    if name == "nsga2":
        out["population"] = integer(value.get("population", 32), "sampler.population", 2, 10_000)
    return out


def _pruner(value: Any, single: bool, steps: int, constrained: bool) -> dict[str, Any]:
    """``pruner``: how trials stop between scenarios.

    ``infeasible`` stops a trial once a constraint can no longer be met (a fallback count or
    a largest deviation only grows with more scenarios); ``median`` also stops a score trial
    whose running score falls below the median of the feasible trials at the same scenario.
    """
    scenarios.checked_object(value, "pruner", set(), {"name", "startup_trials", "warmup_steps"})
    default = "none" if steps < 2 else "median" if single else "infeasible" if constrained else "none"
    name = value.get("name", default)
    if name not in ("median", "infeasible", "none"):
        raise ScenarioError("pruner.name", f"expected median, infeasible or none, got {name!r}")
    if name == "median" and not single:
        raise ScenarioError(
            "pruner.name", "median pruning needs a single objective: give a score instead of objectives"
        )
    if name != "none" and steps < 2:
        raise ScenarioError("pruner.name", "pruning stops a trial between scenarios: the study needs at least two")
    return {
        "name": name,
        "startup_trials": integer(value.get("startup_trials", 8), "pruner.startup_trials", 0, MAX_TRIALS),
        "warmup_steps": integer(value.get("warmup_steps", 0), "pruner.warmup_steps", 0, MAX_TRIALS),
    }


def _fixed(value: Any) -> dict[str, Any]:
    allowed = scenarios.TOP_LEVEL - {"name", "description", "robot", "q0", "trajectory"}
    scenarios.checked_object(value, "fixed", set(), allowed)
    return copy.deepcopy(value)


def validate_spec(data: Any, folder: Path | None = None) -> TuneSpec:
    """Checks a tuning spec and fills in every default.

    Args:
        data: the spec as JSON.
        folder: where relative scenario paths in it are looked up first (the spec file's folder).

    Raises:
        ScenarioError: naming the offending field (``search.relaxation.q_low.low``, ``scenarios[1].q0``, …).
    """
    data = scenarios.checked_object(data, "", {"name", "scenarios"}, TOP_LEVEL)
    name = string(data["name"], "name", 128)
    description = string(data.get("description", ""), "description", empty=True)
    runs = validate_scenarios(data["scenarios"], folder)
    reference = reference_of(data["scenarios"], folder)
    search = validate_search(data.get("search", DEFAULT_SEARCH))
    fixed = _fixed(data.get("fixed", {}))
    if "score" in data and "objectives" in data:
        raise ScenarioError("score", "give objectives or score, not both")
    score = validate_score(data["score"]) if "score" in data else None
    has_human = any("eye" in s["human"] for s in runs)
    has_obstacles = any(s["obstacles"] for s in runs)
    if score is None:
        default = ["mean_manipulability", *(["mean_gaze_distance"] if has_human else []), "max_deviation"]
        objectives = validate_objectives(data.get("objectives", default))
    else:
        objectives = []
    constraints = validate_constraints(data.get("constraints", [{"metric": "fallbacks", "max": 0}]))
    used = [(f"objectives[{i}]", m) for i, m in enumerate(objectives)]
    used += [(f"score.{m}", m) for m in score or {}]
    used += [(f"constraints[{i}].metric", c.metric) for i, c in enumerate(constraints)]
    for where, metric in used:
        needs = METRICS[metric].needs
        if (needs == "human" and not has_human) or (needs == "obstacles" and not has_obstacles):
            what = "a human (human.eye and human.gaze)" if needs == "human" else "obstacles"
            raise ScenarioError(where, f"{metric} needs a scenario with {what}")
    sampler = _sampler(data.get("sampler", {}), multi=score is None)
    pruner = _pruner(data.get("pruner", {}), single=score is not None, steps=len(runs), constrained=bool(constraints))
    batch = integer(data.get("batch", sampler.get("population", 16)), "batch", 1, 10_000)
    trials = integer(data.get("trials", 100), "trials", 1, MAX_TRIALS)
    spec = TuneSpec(
        name=name,
        scenarios=runs,
        reference=reference,
        search=search,
        fixed=fixed,
        objectives=objectives,
        score=score,
        constraints=constraints,
        sampler=sampler,
        pruner=pruner,
        batch=batch,
        trials=trials,
        description=description,
    )
    _check_corners(spec)
    return spec


def _check_corners(spec: TuneSpec) -> None:
    """Every scenario must stay valid with ``fixed``, and at both ends of every searched range.

    (Rules across parameters, such as d_s < d_i, can still fail inside the box: such a trial
    is recorded as failed, and the study goes on.)
    """
    for i, data in enumerate(spec.scenarios):
        try:
            scenarios.validate(apply_settings(data, {}, spec.fixed))
        except ScenarioError as error:
            raise ScenarioError(
                f"fixed.{error.field}", f"makes scenarios[{i}] ({data['name']}) invalid: {error}"
            ) from None
    for corner in ("low", "high"):
        settings = {p.key: p.end(corner) for p in spec.search}
        for i, data in enumerate(spec.scenarios):
            try:
                scenarios.validate(apply_settings(data, settings, spec.fixed))
            except ScenarioError as error:
                culprit = next((p for p in spec.search if p.sets(error.field)), None)
                where = "search"
                if culprit is not None:
                    where = f"search.{culprit.key}" + ("" if culprit.choices else f".{corner}")
                raise ScenarioError(
                    where, f"makes scenarios[{i}] ({data['name']}) invalid at the {corner} end: {error}"
                ) from None


def read_spec(source: str | Path) -> TuneSpec:
    """Loads and checks a spec: a file, or the name of a shipped one (``s4-gaze``, in ``assets/tune/``).

    Relative scenario paths in a spec file are relative to its folder.
    """
    path = file_or_shipped(source, "tune")
    return validate_spec(parse_json(read_text(path, "tuning spec")), path.parent if isinstance(path, Path) else None)
