"""``python -m solver run`` through the command line (docs/scenarios.md, "The `solver` command")."""

import json
import subprocess
import sys

import pytest

from solver import bench, runner, scenario
from solver.__main__ import main
from tests.conftest import Q_HOME

ROOT = __import__("pathlib").Path(__file__).resolve().parent.parent
VALID = {"name": "cli", "q0": Q_HOME, "trajectory": {"duration": 0.2, "goal": {"offset": [0, 0, 0.02]}}}


def solver(*args, stdin=None):
    return subprocess.run(
        [sys.executable, "-m", "solver", *args], input=stdin, capture_output=True, text=True, cwd=ROOT, timeout=120
    )


def test_run_writes_result_and_plot(tmp_path):
    out, figure = tmp_path / "r.json", tmp_path / "f.png"
    done = solver("run", "s1-vertical", "--out", str(out), "--plot", str(figure))
    assert done.returncode == 0, done.stderr
    result = json.loads(out.read_text())
    assert len(result["t"]) == 301 and result["summary"]["max_position_error"] < 1e-3
    assert figure.read_bytes()[:4] == b"\x89PNG"


def test_run_reads_standard_input(tmp_path):
    out = tmp_path / "r.json"
    done = solver("run", "-", "--out", str(out), stdin=json.dumps(VALID))
    assert done.returncode == 0, done.stderr
    assert json.loads(out.read_text())["scenario"] == "cli"


def with_(path: str, value):
    data = json.loads(json.dumps(VALID))
    *parents, last = path.split(".")
    node = data
    for key in parents:
        node = node.setdefault(key, {})
    node[last] = value
    return data


BAD = [
    (with_("colour", "red"), "colour"),
    (with_("q0", Q_HOME[:6]), "q0"),
    (with_("q0", [*Q_HOME[:3], 9.0, *Q_HOME[4:]]), "q0[3]"),
    (with_("dt", 0), "dt"),
    (with_("dt", -0.01), "dt"),
    (with_("trajectory.duration", 0), "trajectory.duration"),
    (with_("trajectory.duration", -1), "trajectory.duration"),
    (with_("robot", "ur99"), "robot"),
    (with_("collision.d_s", 0.2), "collision.d_s"),
    (with_("collision.xi", "fast"), "collision.xi"),
    (with_("manipulability.alpha", -1), "manipulability.alpha"),
    (with_("manipulability.order", 3), "manipulability.order"),
    (with_("manipulability.wrong", 1), "manipulability.wrong"),
    (with_("human", {"eye": [1, 0, 0], "gaze": [0, 0, 0], "beta": 1}), "human.gaze"),
    (with_("relaxation.bound", [20] * 5), "relaxation.bound"),
    (with_("obstacles", [{"id": "b", "shape": "sphere", "center": [0, 0, 0], "radius": 0}]), "obstacles[0].radius"),
    (with_("obstacles", [{"id": "b", "shape": "sphere", "center": [0, 0, 0], "radius": -0.1}]), "obstacles[0].radius"),
    (with_("obstacles", [{"id": "b", "shape": "cone", "center": [0, 0, 0]}]), "obstacles[0].shape"),
    (
        with_("trajectory.goal", {"position": [0.5, -0.5, 0.2], "orientation": [2, 0, 0, 0]}),
        "trajectory.goal.orientation",
    ),
    (with_("joint_limits.rho_s", 0.5), "joint_limits.rho_s"),
]


@pytest.mark.parametrize("data,field", BAD, ids=[f for _, f in BAD])
def test_bad_scenario_exits_2_naming_the_field(tmp_path, data, field):
    out = tmp_path / "r.json"
    scenario_file = tmp_path / "s.json"
    scenario_file.write_text(json.dumps(data))
    done = solver("run", str(scenario_file), "--out", str(out))
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and field in lines[0], done.stderr
    assert not out.exists()


def test_nan_is_rejected(tmp_path):
    out = tmp_path / "r.json"
    text = json.dumps(VALID).replace('"duration": 0.2', '"duration": NaN')
    done = solver("run", "-", "--out", str(out), stdin=text)
    assert done.returncode == 2 and "trajectory.duration" in done.stderr and not out.exists()


def test_missing_file_and_bad_json(tmp_path):
    assert solver("run", str(tmp_path / "nope.json"), "--out", str(tmp_path / "r.json")).returncode == 2
    done = solver("run", "-", "--out", str(tmp_path / "r.json"), stdin="{not json")
    assert done.returncode == 2 and "JSON" in done.stderr


# Positions within ±100 m, obstacle speeds within ±10 m/s: the same bounds as the app's.
FAR = [
    (with_("trajectory.goal", {"offset": [0.0, 0.0, 1e300]}), "trajectory.goal.offset[2]"),
    (
        with_("trajectory", {"waypoints": [{"goal": {"position": [0.5, -0.5, 150.0]}, "duration": 0.2}]}),
        "trajectory.waypoints[0].goal.position[2]",
    ),
    (with_("obstacles", [{"shape": "sphere", "center": [0.5, 1e300, 0.5], "radius": 0.1}]), "obstacles[0].center[1]"),
    (with_("obstacles", [{"shape": "capsule", "a": [0, 0, 0], "b": [-101, 0, 0], "radius": 0.1}]), "obstacles[0].b[0]"),
    (
        with_("obstacles", [{"shape": "sphere", "center": [0.5, 0, 0.5], "radius": 0.1, "velocity": [0, 0, 11]}]),
        "obstacles[0].velocity[2]",
    ),
    (with_("human", {"eye": [-1e300, 0.0, 1.0], "gaze": [1.0, 0.0, 0.0]}), "human.eye[0]"),
    (with_("human", {"eye": [1.0, 0.0, 1.0], "gaze": [-1e6, 0.0, 0.0]}), "human.gaze[0]"),
]


@pytest.mark.parametrize("data,field", FAR, ids=[f for _, f in FAR])
def test_positions_beyond_the_workspace_exit_2_at_once_naming_the_field(tmp_path, monkeypatch, capsys, data, field):
    # "At once" counted in what runs, not in wall time: the validation refuses it before any period
    monkeypatch.setattr(runner, "run", lambda loaded: pytest.fail("the run started"))
    source, out = tmp_path / "far.json", tmp_path / "r.json"
    source.write_text(json.dumps(data))
    assert main(["run", str(source), "--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {field}: "), lines
    assert list(tmp_path.iterdir()) == [source]


def test_the_workspace_bound_itself_is_allowed():
    data = with_("trajectory.goal", {"offset": [0.0, 0.0, -100.0]})
    data["obstacles"] = [{"shape": "sphere", "center": [100.0, -100.0, 0.0], "radius": 0.1, "velocity": [10, 0, -10]}]
    data["human"] = {"eye": [-100.0, 0.0, 1.0], "gaze": [1000.0, 0.0, 0.0]}
    assert scenario.validate(data).data["trajectory"]["goal"]["offset"] == [0.0, 0.0, -100.0]


def test_run_makes_the_missing_folders_of_its_outputs(tmp_path):
    out, figure = tmp_path / "new" / "dir" / "r.json", tmp_path / "figures" / "f.png"
    done = solver("run", "-", "--out", str(out), "--plot", str(figure), stdin=json.dumps(VALID))
    assert done.returncode == 0, done.stderr
    assert json.loads(out.read_text())["scenario"] == "cli"
    assert figure.read_bytes()[:4] == b"\x89PNG"


def unwritable(folder, suffix=".json"):
    """Output paths no command can write: a folder, and a file below a file."""
    (folder / f"taken{suffix}").mkdir(exist_ok=True)
    (folder / "plain").write_text("")
    return [folder / f"taken{suffix}", folder / "plain" / f"r{suffix}"]


def test_run_refuses_an_output_it_cannot_write_before_the_run(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(runner, "run", lambda loaded: pytest.fail("the run started"))
    source = tmp_path / "s.json"
    source.write_text(json.dumps(VALID))
    good = str(tmp_path / "r.json")
    cases = [["--out", str(path)] for path in unwritable(tmp_path)]
    cases += [["--out", good, "--plot", str(path)] for path in [*unwritable(tmp_path, ".png"), tmp_path / "f.xyz"]]
    for options in cases:
        assert main(["run", str(source), *options]) == 2, options
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"error: {options[-2]}: "), lines
        assert not (tmp_path / "r.json").exists()


def test_bench_json_folders_are_made_and_a_bad_path_refused_before_timing(tmp_path, monkeypatch, capsys):
    timed = []

    def measure(repeat, periods, path):
        timed.append(path)
        path.write_text("{}")
        return 0

    monkeypatch.setattr(bench, "main", measure)
    for path in unwritable(tmp_path):
        assert main(["bench", "--json", str(path)]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: --json: "), lines
    assert timed == []
    path = tmp_path / "new" / "bench.json"
    assert main(["bench", "--json", str(path), "--repeat", "1"]) == 0
    assert timed == [path] and path.read_text() == "{}"


@pytest.mark.parametrize(
    "command",
    [
        ["-m", "solver"],
        ["-m", "solver", "run"],
        ["-m", "solver", "bench"],
        ["-m", "solver", "tune"],
        ["-m", "app"],
        ["-m", "app.tracker"],
    ],
)
def test_every_command_s_help_exits_0(command):
    """The first thing a new user types."""
    done = subprocess.run([sys.executable, *command, "--help"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "usage:" in done.stdout


def test_the_readme_s_python_example_runs_and_moves_the_hand():
    """The README's example of the controller from Python, as a user would paste it."""
    readme = (ROOT / "README.md").read_text()
    example = readme.split("```python\n", 1)[1].split("```", 1)[0]
    check = (
        "\nassert command.status == 'ok'"
        "\nassert abs(KinematicState(robot, q).p_ee - start.p_ee - [0.1, 0, 0]).max() < 1e-3\n"
    )
    done = subprocess.run([sys.executable, "-c", example + check], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
