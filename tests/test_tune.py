"""The weight tuner: studies, the cluster path, resuming, bad specs, outputs."""

import copy
import csv
import json
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import optuna
import pytest

from solver import runner, scenario
from solver.errors import ScenarioError
from solver.files import asset
from solver.tune import tune
from solver.tune.family import expand_family
from solver.tune.report import plot_importance, plot_pareto, write_best, write_table
from solver.tune.spec import read_spec, validate_spec
from tests.conftest import Q_HOME

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent
EYE, GAZE = [1.2, -0.9, 0.6], [-1.0, 0.6, -0.6]

# 0.3 s scenarios (30 periods): a trial takes a few tens of milliseconds.
SHORT = {
    "name": "short",
    "q0": Q_HOME,
    "trajectory": {"duration": 0.3, "goal": {"offset": [0.0, 0.03, 0.01]}},
    "human": {"eye": EYE, "gaze": GAZE, "beta": 100.0},
    "relaxation": {"enabled": True, "t_rho": 0.1},
}
SPEC = {
    "name": "small",
    "scenarios": [SHORT],
    "search": {
        "manipulability.alpha": {"low": 10.0, "high": 1e5, "log": True},
        "human.beta": {"low": 10.0, "high": 1e4, "log": True},
        "human.approach": ["linear", "quadratic"],
        "relaxation.q_low": {"low": 1e-3, "high": 1e2, "log": True},
        "relaxation.e_max": {"low": 0.01, "high": 0.3},
    },
    "objectives": ["mean_manipulability", "mean_gaze_distance", "max_deviation"],
    "sampler": {"name": "nsga2", "seed": 3, "population": 4},
}


def spec_with(**changes) -> dict:
    data = copy.deepcopy(SPEC)
    data.update(changes)
    return data


def params_and_values(result):
    return [(t.number, t.params, t.values) for t in result.trials]


def test_small_study_finds_a_front_and_beats_nothing_it_should_not():
    result = tune(SPEC, 8, workers=0)
    assert [t.number for t in result.trials] == list(range(8))
    assert all(t.state == "complete" and len(t.values) == 3 for t in result.trials)
    assert result.pareto and result.best in result.pareto
    # Nothing on the front is beaten on every objective by another feasible trial.
    for a in result.pareto:
        for b in result.trials:
            if b.feasible:
                signs = [1, -1, -1]
                better = [s * (vb - va) > 0 for s, va, vb in zip(signs, a.values, b.values)]
                no_worse = [s * (vb - va) >= 0 for s, va, vb in zip(signs, a.values, b.values)]
                assert not (all(no_worse) and any(better))
    # The baseline is the scenario as given, scored the same way.
    assert result.baseline.number == -1 and result.baseline.values is not None
    assert result.baseline.params["human.beta"] == 100.0


def test_same_spec_same_trials():
    first, second = tune(SPEC, 8, workers=0), tune(SPEC, 8, workers=0)
    assert params_and_values(first) == params_and_values(second)
    other = tune(spec_with(sampler={"name": "nsga2", "seed": 4, "population": 4}), 8, workers=0)
    assert params_and_values(other) != params_and_values(first)


def test_local_dask_cluster_runs_the_same_study(tmp_path):
    import distributed  # dask[distributed] is a dependency: missing is an error, not a skip

    spec_file, out = tmp_path / "spec.json", tmp_path / "r.json"
    spec_file.write_text(json.dumps(SPEC))
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=2, processes=False, protocol="tcp", host="127.0.0.1", dashboard_address=None
    ) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        on_cluster = tune(SPEC, 8, dask=address)
        # The command line, from another process, on the same cluster.
        done = solver_cli("tune", str(spec_file), "--out", str(out), "--trials", "8", "--dask", address, "--quiet")
    assert on_cluster.engine.startswith("Dask cluster at tcp://127.0.0.1:")
    assert done.returncode == 0, done.stderr
    assert "Dask cluster at tcp://127.0.0.1:" in done.stdout
    # Batches of a fixed size, told in trial order: the workers change nothing.
    local = params_and_values(tune(SPEC, 8, workers=0))
    assert params_and_values(on_cluster) == local
    from_cli = [(t["number"], t["params"], t["values"]) for t in json.loads(out.read_text())["trials"]]
    assert from_cli == local


def test_unreachable_cluster_exits_2_and_writes_nothing(tmp_path, monkeypatch, capsys):
    import solver.tune.pool
    from solver.__main__ import main

    monkeypatch.setattr(solver.tune.pool, "CONNECT_TIMEOUT", 1.0)
    spec_file = tmp_path / "spec.json"
    spec_file.write_text(json.dumps(SPEC))
    with socket.socket() as probe:  # a loopback port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    assert main(["tune", str(spec_file), "--out", str(tmp_path / "r.json"), "--dask", f"tcp://127.0.0.1:{port}"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "--dask" in lines[0]
    assert list(tmp_path.iterdir()) == [spec_file]


def test_resume_from_sqlite(tmp_path):
    db = tmp_path / "study.db"
    first = tune(SPEC, 3, storage=db, workers=0)
    second = tune(SPEC, 3, storage=db, workers=0)
    assert [t.number for t in second.trials] == list(range(6)) and second.new_trials == 3
    stored = optuna.load_study(study_name="small", storage=f"sqlite:///{db}")
    assert len(stored.trials) == 6
    assert [t.params for t in stored.trials[:3]] == [t.params for t in first.trials]
    assert (
        stored.trials[5].user_attrs["metrics"]["mean_manipulability"] == second.trials[5].metrics["mean_manipulability"]
    )
    # The resumed sampler does not replay the first run's draws.
    assert stored.trials[3].params != stored.trials[0].params
    with pytest.raises(ScenarioError, match="search") as error:
        tune(spec_with(search={"manipulability.alpha": {"low": 1.0, "high": 10.0, "log": True}}), 1, storage=db)
    assert error.value.field == "search"


def test_score_study_with_pruning_reports_per_scenario():
    second = {**SHORT, "name": "second", "trajectory": {"duration": 0.4, "goal": {"offset": [0.0, -0.03, 0.02]}}}
    third = {**SHORT, "name": "third", "trajectory": {"duration": 0.2, "goal": {"offset": [0.0, 0.0, 0.02]}}}
    spec = spec_with(
        scenarios=[SHORT, second, third],
        score={"mean_manipulability": 1.0, "mean_gaze_distance": 1.0},
        sampler={"name": "tpe", "seed": 0},
        pruner={"name": "median", "startup_trials": 2},
        batch=4,
    )
    del spec["objectives"]
    result = tune(spec, 16, workers=0)
    assert result.spec.value_names == ["score"] and result.spec.pruner["name"] == "median"
    assert {t.state for t in result.trials} <= {"complete", "pruned"}
    pruned = [t for t in result.trials if t.state == "pruned"]
    assert pruned and all(len(t.scenarios) < 3 for t in pruned)
    assert all(len(t.scenarios) == 3 for t in result.trials if t.state == "complete")
    # Stopped below the feasible median (no constraint here: every complete trial is feasible) of
    # the trials complete when it was decided, those of the earlier batches; and only then.
    by_number = {t.number: t for t in result.study.trials}

    def median_before(number: int, step: int) -> float | None:
        peers = [
            t.intermediate_values[step]
            for t in result.study.trials
            if t.state == optuna.trial.TrialState.COMPLETE
            and t.number < number // 4 * 4
            and step in t.intermediate_values
        ]
        return float(np.median(peers)) if len(peers) >= 2 else None  # startup_trials

    for t in pruned:
        steps = by_number[t.number].intermediate_values
        assert steps, t.number  # stopped by a score it reported
        last = max(steps)
        assert len(t.scenarios) == last + 1
        median = median_before(t.number, last)
        assert median is not None and steps[last] < median, (t.number, last, steps[last], median)
        assert all(
            median_before(t.number, s) is None or v >= median_before(t.number, s) for s, v in steps.items() if s < last
        )
    for t in result.trials:
        if t.state == "complete":
            for step, value in by_number[t.number].intermediate_values.items():
                median = median_before(t.number, step)
                assert median is None or value >= median, (t.number, step, value, median)
    feasible = [t for t in result.trials if t.feasible]
    assert feasible and result.pareto == [max(feasible, key=lambda t: t.values[0])]
    assert params_and_values(result) == params_and_values(tune(spec, 16, workers=0))


def test_multi_objective_study_stops_trials_that_cannot_be_feasible():
    second = {**SHORT, "name": "second", "trajectory": {"duration": 0.4, "goal": {"offset": [0.0, -0.03, 0.02]}}}
    limit = {"metric": "max_deviation", "max": 5e-4}
    spec = spec_with(scenarios=[SHORT, second], constraints=[limit], sampler={"name": "random", "seed": 1}, batch=8)
    result = tune(spec, 16, workers=0)
    assert result.spec.pruner["name"] == "infeasible"
    pruned = [t for t in result.trials if t.state == "pruned"]
    assert pruned and all(len(t.scenarios) == 1 and t.metrics["max_deviation"] > 5e-4 for t in pruned)
    assert all(t.state == "complete" for t in result.trials if t not in pruned)


def test_family_samples_goals_and_people_reproducibly():
    family = {
        "base": SHORT,
        "count": 5,
        "seed": 7,
        "goal_box": {"low": [0.55, -0.6, 0.1], "high": [0.7, -0.4, 0.3]},
        "human": {"distance": [1.0, 1.6], "azimuth": [-60, 0], "height": [0.3, 0.6]},
    }
    runs = expand_family(family, "family")
    assert runs == expand_family(family, "family")
    goals = [r["trajectory"]["goal"]["position"] for r in runs]
    assert len({tuple(g) for g in goals}) == 5
    assert all(0.55 <= g[0] <= 0.7 and -0.6 <= g[1] <= -0.4 for g in goals)
    assert all(1.0 <= (r["human"]["eye"][0] ** 2 + r["human"]["eye"][1] ** 2) ** 0.5 <= 1.6 for r in runs)
    assert [r["name"] for r in runs] == [f"short-{k:03d}" for k in range(5)]
    assert validate_spec(spec_with(scenarios=[{"family": family}])).scenarios == runs


def test_outputs_load_and_best_settings_run(tmp_path):
    spec = spec_with(sampler={"name": "random", "seed": 0}, batch=8)
    spec["scenarios"] = [{**SHORT, "trajectory": {"duration": 0.1, "goal": {"offset": [0, 0.01, 0]}}}]
    result = tune(spec, 24, workers=0)
    best = tmp_path / "best.json"
    assert write_best(result, best)
    loaded = scenario.read(best)
    assert loaded.name == "short-tuned"
    for key, value in result.best.params.items():
        section, name = key.split(".")
        if name == "e_max":
            assert loaded.data["relaxation"]["bound"] == pytest.approx([value / 0.01] * 6)
        else:
            assert loaded.data[section][name] == value
    rerun = runner.run(loaded)["summary"]
    assert rerun["mean_manipulability_normalized"] == pytest.approx(result.best.metrics["mean_manipulability"])
    for suffix in (".json", ".csv", ".parquet"):
        write_table(result, tmp_path / f"t{suffix}")
    document = json.loads((tmp_path / "t.json").read_text())
    assert len(document["trials"]) == 24 and document["summary"]["best"]["number"] == result.best.number
    rows = list(csv.DictReader((tmp_path / "t.csv").open()))
    assert len(rows) == 25 and rows[0]["state"] == "baseline"
    pq = pytest.importorskip("pyarrow.parquet")
    assert pq.read_table(tmp_path / "t.parquet").num_rows == 25
    plot_pareto(result, tmp_path / "p.png")
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"
    assert set(result.importances) == {"mean_manipulability", "mean_gaze_distance", "max_deviation"}
    assert plot_importance(result, tmp_path / "i.png")
    assert (tmp_path / "i.png").read_bytes()[:4] == b"\x89PNG"


def changed(path: str, value) -> dict:
    """SPEC with the value at ``path`` (``/``-separated, list indices as numbers) replaced."""
    data = copy.deepcopy(SPEC)
    *parents, last = path.split("/")
    node = data
    for key in parents:
        node = node[int(key)] if isinstance(node, list) else node.setdefault(key, {})
    node[int(last) if isinstance(node, list) else last] = value
    return data


BAD = [
    (changed("colour", 1), "colour"),
    (changed("name", ""), "name"),
    (changed("scenarios", []), "scenarios"),
    (changed("scenarios", ["no-such-scenario"]), "scenarios[0]"),
    (changed("scenarios/0/q0", [0.0] * 6), "scenarios[0].q0"),
    (changed("scenarios/0/collision", {"d_s": 0.3}), "scenarios[0].collision.d_s"),
    (changed("search/manipulability.omega", {"low": 1, "high": 2}), "search.manipulability.omega"),
    (changed("search/manipulability.alpha", {"low": -1.0, "high": 10.0}), "search.manipulability.alpha.low"),
    (
        changed("search/manipulability.alpha", {"low": 0.0, "high": 10.0, "log": True}),
        "search.manipulability.alpha.low",
    ),
    (changed("search/manipulability.alpha", {"low": 10.0, "high": 1.0}), "search.manipulability.alpha.high"),
    (changed("search/relaxation.t_rho", {"low": 0.1, "high": 500.0}), "search.relaxation.t_rho.high"),
    (changed("search/human.approach", ["linear", "cubic"]), "search.human.approach[1]"),
    (changed("search/relaxation.e_max", {"low": 0.01, "high": 50.0}), "search.relaxation.e_max.high"),
    (changed("objectives", ["mean_manipulability", "speed"]), "objectives[1]"),
    (changed("objectives", ["min_obstacle_distance"]), "objectives[0]"),
    (changed("objectives/0", {"metric": "mean_manipulability", "direction": "minimize"}), "objectives[0].direction"),
    (changed("score", {"mean_manipulability": 1.0}), "score"),
    (changed("constraints", [{"metric": "fallbacks", "below": 0}]), "constraints[0].below"),
    (changed("constraints", [{"metric": "fallbacks", "max": 0, "min": 1}]), "constraints[0]"),
    (changed("sampler/name", "cmaes"), "sampler.name"),
    (changed("sampler/population", 1), "sampler.population"),
    (changed("pruner", {"name": "median"}), "pruner.name"),
    (changed("batch", 0), "batch"),
    (changed("trials", 2.5), "trials"),
    (changed("fixed", {"relaxation": {"q_low": -1.0}}), "fixed.relaxation.q_low"),
    (changed("fixed", {"q0": [0.0] * 7}), "fixed.q0"),
    (
        changed(
            "scenarios", [{"family": {"base": SHORT, "count": 0, "offset_box": {"low": [0] * 3, "high": [0] * 3}}}]
        ),
        "scenarios[0].family.count",
    ),
    (changed("scenarios", [{"family": {"base": SHORT, "count": 2}}]), "scenarios[0].family"),
    (
        changed(
            "scenarios", [{"family": {"base": SHORT, "count": 2, "goal_box": {"low": [1, 0, 0], "high": [0, 0, 0]}}}]
        ),
        "scenarios[0].family.goal_box.high[0]",
    ),
]


@pytest.mark.parametrize("data,field", BAD, ids=[f for _, f in BAD])
def test_bad_spec_names_the_field(data, field):
    with pytest.raises(ScenarioError) as error:
        validate_spec(data)
    assert error.value.field == field, str(error.value)


def solver_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "solver", *args], capture_output=True, text=True, cwd=ROOT, timeout=120
    )


def test_cli_rejects_a_bad_spec_with_one_line_and_writes_nothing(tmp_path):
    spec_file = tmp_path / "spec.json"
    spec_file.write_text(json.dumps(changed("search/relaxation.q_low", {"low": 1.0, "high": "big"})))
    out = tmp_path / "r.json"
    done = solver_cli("tune", str(spec_file), "--out", str(out))
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "search.relaxation.q_low.high" in lines[0], done.stderr
    assert list(tmp_path.iterdir()) == [spec_file]
    done = solver_cli("tune", str(spec_file), "--out", str(tmp_path / "r.xlsx"))
    assert done.returncode == 2 and "--out" in done.stderr


def test_cli_runs_on_local_processes_and_resumes(tmp_path):
    spec_file = tmp_path / "spec.json"
    spec_file.write_text(json.dumps(SPEC))
    out = tmp_path / "r.csv"
    for workers in ("2", "0"):  # local processes, then in this process: the same study goes on
        done = solver_cli("tune", str(spec_file), "--out", str(out), "--trials", "3", "--workers", workers, "--quiet")
        assert done.returncode == 0, done.stderr
        assert ("2 local worker processes" if workers == "2" else "in this process") in done.stdout
    assert "6 in the study" in done.stdout
    assert len(list(csv.DictReader(out.open()))) == 7
    assert scenario.read(tmp_path / "r.best.json").name == "short-tuned"
    assert (tmp_path / "r.pareto.png").exists() and (tmp_path / "r.log").exists()


def test_cli_goes_on_with_a_study_an_earlier_version_kept_in_sqlite(tmp_path):
    """Without --storage the study is a journal file next to --out; an SQLite study already
    there (the default before) goes on instead of a new one starting."""
    spec_file = tmp_path / "spec.json"
    spec_file.write_text(json.dumps(SPEC))
    out = tmp_path / "r.csv"
    options = ["--trials", "2", "--workers", "0", "--quiet", "--no-plots"]
    first = solver_cli("tune", str(spec_file), "--out", str(out), "--storage", str(tmp_path / "r.db"), *options)
    assert first.returncode == 0, first.stderr
    again = solver_cli("tune", str(spec_file), "--out", str(out), *options)
    assert again.returncode == 0, again.stderr
    assert "4 in the study" in again.stdout and not (tmp_path / "r.log").exists()


def test_cli_makes_the_missing_folders_of_every_output(tmp_path, capsys):
    from solver.__main__ import main

    spec_file = tmp_path / "spec.json"
    spec_file.write_text(json.dumps(SPEC))
    out, best, storage = tmp_path / "out" / "s4.json", tmp_path / "picked" / "b.json", tmp_path / "db" / "s.log"
    options = ["--trials", "2", "--workers", "0", "--quiet"]
    assert main(["tune", str(spec_file), "--out", str(out), *options]) == 0, capsys.readouterr().err
    assert json.loads(out.read_text())["summary"]["trials"] == 2
    assert (out.parent / "s4.log").exists() and (out.parent / "s4.best.json").exists()
    assert (out.parent / "s4.pareto.png").exists()
    more = ["--best", str(best), "--storage", str(storage)]
    assert main(["tune", str(spec_file), "--out", str(out), *more, *options]) == 0, capsys.readouterr().err
    assert best.exists() and storage.exists()


def test_cli_refuses_an_output_it_cannot_write_before_the_study(tmp_path, monkeypatch, capsys):
    import solver.tune.study
    from solver.__main__ import main

    monkeypatch.setattr(solver.tune.study, "tune", lambda *args, **kwargs: pytest.fail("the study started"))
    spec_file = tmp_path / "spec.json"
    spec_file.write_text(json.dumps(SPEC))
    (tmp_path / "taken.json").mkdir()
    (tmp_path / "plain").write_text("")
    good = ["--out", str(tmp_path / "r.json")]
    for options in (
        ["--out", str(tmp_path / "taken.json")],
        ["--out", str(tmp_path / "plain" / "r.json")],
        [*good, "--best", str(tmp_path / "taken.json")],
        [*good, "--storage", str(tmp_path / "plain" / "r.db")],
    ):
        assert main(["tune", str(spec_file), *options]) == 2, options
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"error: {options[-2]}: "), lines
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plain", "spec.json", "taken.json"]


def test_shipped_example_specs_are_valid_and_read_by_name():
    names = sorted(p.name.removesuffix(".json") for p in asset("tune").iterdir())
    assert "s4-gaze" in names
    for name in names:
        assert read_spec(name).name == name


def test_equal_settings_run_once(monkeypatch):
    import solver.tune.study

    calls = []
    real = solver.tune.study.evaluate
    monkeypatch.setattr(solver.tune.study, "evaluate", lambda data: calls.append(data) or real(data))
    spec = spec_with(search={"human.approach": ["linear", "quadratic"]}, sampler={"name": "random", "seed": 0}, batch=3)
    result = tune(spec, 9, workers=0)
    assert len(result.trials) == 9 and all(t.state == "complete" for t in result.trials)
    assert len(calls) == 1 + 2  # the baseline, then each approach once
    by_setting = {}
    for t in result.trials:
        assert by_setting.setdefault(t.params["human.approach"], t.values) == t.values
