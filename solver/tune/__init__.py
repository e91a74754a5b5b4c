"""The weight tuner: an Optuna study whose trials are plain offline scenario runs.

``python -m solver tune`` (:mod:`solver.tune.cli`) and the app's Tune panel both call
:func:`tune` on a spec from :func:`read_spec` or :func:`validate_spec`::

    from solver.tune import read_spec, tune
    result = tune(read_spec("s4-gaze"), 200, workers=2)  # a shipped spec's name, or a spec file
    result.pareto, result.best.params, result.best_scenario(), result.importances

The public names are loaded on first use, so that ``python -m solver run``, which registers
the ``tune`` command from :mod:`solver.tune.cli`, does not pay for importing Optuna.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from solver.tune.pool import ClusterError
    from solver.tune.spec import TuneSpec, read_spec, validate_spec
    from solver.tune.study import Progress, TrialRecord, TuneResult, tune

_HOMES = {
    "ClusterError": "solver.tune.pool",
    "TuneSpec": "solver.tune.spec",
    "read_spec": "solver.tune.spec",
    "validate_spec": "solver.tune.spec",
    "Progress": "solver.tune.study",
    "TrialRecord": "solver.tune.study",
    "TuneResult": "solver.tune.study",
    "tune": "solver.tune.study",
}
__all__ = [
    "ClusterError",
    "Progress",
    "TrialRecord",
    "TuneResult",
    "TuneSpec",
    "read_spec",
    "tune",
    "validate_spec",
]


def __getattr__(name: str) -> Any:
    if name not in _HOMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_HOMES[name]), name)
