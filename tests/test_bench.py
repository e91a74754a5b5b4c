"""``python -m solver bench`` with tiny repetition counts: the table's structure, not its timings."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from solver import bench

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parent.parent


# Runs the command line, with pin-pink importable or not (it is in the bench extra only).
LAUNCH = "import sys; {hide}from solver.__main__ import main; sys.exit(main(sys.argv[1:]))"


@pytest.mark.parametrize("hide_pink", [False, True], ids=["pink as installed", "pink missing"])
def test_bench_reports_every_measurement_finite_and_positive(tmp_path, hide_pink):
    out = tmp_path / "bench.json"
    launch = LAUNCH.format(hide="sys.modules['pink'] = None; " if hide_pink else "")
    done = subprocess.run(
        [sys.executable, "-c", launch, "bench", "--repeat", "1", "--periods", "20", "--json", str(out)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    report = json.loads(out.read_text())
    names = [row["name"] for row in report["rows"]]
    for expected in (
        "full period, relaxed",
        "  kinematics",
        "  distances",
        "  gradients",
        "  QP assembly",
        "  QP solve",
        "full period, strict",
        "full period with the papers' numeric gradient",
        "full period with the second-order term",
        "pink: frame + posture task, ProxQP",
        *bench.PLACO_VARIANTS.values(),
        "∇m exact (from J), Python",
        "∇m numeric (2n Jacobians), Python",
        "∇m exact (from J), in the core",
        "∇m numeric (2n Jacobians), in the core",
        *(f"{count} obstacles beyond d_i" for count in bench.OBSTACLE_COUNTS),
        "added per obstacle beyond d_i",
        "20-period scenario end to end",
        f"{bench.S4} run, 600 periods, end to end",
        "  end to end per period",
        "  per period from outside",
        "peak memory of the process",
    ):
        assert expected in names
    assert sum(name.startswith(robot) for name in names for robot in bench.ROBOTS) == len(bench.ROBOTS)
    for row in report["rows"]:
        value = row["median"]
        if value is None:  # pink is in the bench extra and PlaCo in .venv-peers, which the tests need not have
            if row["name"].startswith("pink"):
                assert bench.PINK_MISSING in row["note"]
            else:
                assert row["name"] in bench.PLACO_VARIANTS.values() and bench.PLACO_MISSING in row["note"]
            continue
        assert math.isfinite(value), row
        assert row["ratio"] is None or math.isfinite(row["ratio"]), row
        # differences of two medians, the second of two new processes: may be ≤ 0 in so short a run
        if row["name"] not in ("added per obstacle beyond d_i", "  per period from outside"):
            assert value > 0 and (row["ratio"] is None or row["ratio"] > 0), row
    assert [t["name"] for t in report["targets"]] == list(bench.TARGETS)
    for target in report["targets"]:
        if target["met"] is None:  # a peer that is not installed
            assert target["name"] in (
                "full period / pink period",
                "end to end per period / PlaCo frame + manipulability",
                "from outside per period / PlaCo frame + manipulability",
            )
            assert target["value"] is None
        else:
            assert isinstance(target["met"], bool) and math.isfinite(target["value"])
    table = done.stdout
    assert table.startswith("| measurement | median | ratio | note |")
    assert all(name in table for name in names)
    assert report["machine"]["cores"] and report["machine"]["cpu"] in table


# The PlaCo rows come from a script run with .venv-peers' Python; here a fake script stands in for it.
FAKE_PEER = """
import json, sys

spec = json.load(sys.stdin)
assert spec["joints"] == [f"right_{j}" for j in ("s0", "s1", "e0", "e1", "w0", "w1", "w2")], spec["joints"]
assert spec["q0"] == [0.3, -0.4, -0.8, 1.2, 0.5, 1.0, 0.0] and spec["dt"] == 0.01 and spec["frame"] == "right_gripper"
assert spec["urdf"].endswith("baxter.urdf")
print(json.dumps({
    "placo": "9.9.9",
    "start_error": 0.0,
    "variants": {
        "frame": {"median_us": 2.0, "periods_us": [1.0, 2.0, 30.0]},
        "manipulability": {"median_us": 7.0, "periods_us": [len(spec["targets"])] * 3},
        "frame, whole robot": {"median_us": 4.0, "periods_us": [4.0]},
        "manipulability, whole robot": {"median_us": 8.0, "periods_us": [8.0]},
    },
}))
"""


def test_placo_rows_read_not_measured_without_a_peers_venv(tmp_path):
    data = bench.bench_scenario(periods=20)
    run = bench.placo_run(data, python=tmp_path / ".venv-peers" / "bin" / "python")
    assert run == {"error": bench.PLACO_MISSING}
    rows = bench.peer_rows([run, run], relaxed=500.0)
    assert [r["name"] for r in rows] == list(bench.PLACO_VARIANTS.values())
    for r in rows:
        assert r["median"] is None and r["ratio"] is None
        assert r["note"] == f"not measured: {bench.PLACO_MISSING}"
    report = {"rows": rows, "targets": [], "machine": bench.machine(), "repeat": 1, "periods": 20}
    assert f"| {bench.PLACO_VARIANTS['frame']} | — |  | not measured: " in bench.format_table(report)


def test_placo_rows_parse_the_peer_scripts_report(tmp_path):
    script = tmp_path / "fake_peer.py"
    script.write_text(FAKE_PEER)
    data = bench.bench_scenario(periods=20)
    spec = bench.placo_spec(data)
    assert len(spec["targets"]) == 20 and spec["targets"][-1] != spec["start"]
    runs = [bench.placo_run(data, python=Path(sys.executable), script=script) for _ in range(2)]
    frame, manipulability, whole_frame, whole_manipulability = bench.peer_rows(runs, relaxed=40.0)
    assert whole_frame["name"] == bench.PLACO_VARIANTS["frame, whole robot"] and whole_frame["median"] == 4.0
    assert whole_manipulability["median"] == 8.0 and whole_manipulability["ratio"] == 5.0
    assert frame["name"] == bench.PLACO_VARIANTS["frame"]
    assert frame["median"] == 2.0 and frame["ratio"] == 20.0  # median over both runs' periods
    assert manipulability["median"] == 20.0 and manipulability["ratio"] == 2.0  # a period per target
    assert "PlaCo 9.9.9" in frame["note"] and "not measured" not in frame["note"]


@pytest.mark.parametrize(
    "body, why",
    [
        ("import sys; sys.exit('placo blew up')", "the PlaCo peer script failed: placo blew up"),
        ("print('hello')", "the PlaCo peer script printed no report"),
        ("print('{\"variants\": {}}')", "the PlaCo peer script printed no report"),
    ],
    ids=["exits non-zero", "prints no JSON", "reports no variants"],
)
def test_a_failing_peer_script_leaves_the_placo_rows_not_measured(tmp_path, body, why):
    script = tmp_path / "bad_peer.py"
    script.write_text(body)
    run = bench.placo_run(bench.bench_scenario(periods=20), python=Path(sys.executable), script=script)
    assert run == {"error": why}
    assert {r["note"] for r in bench.peer_rows([run], relaxed=40.0)} == {f"not measured: {why}"}
