"""``python -m solver bench`` with tiny repetition counts: the table's structure, not its timings."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from solver import bench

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
        "∇m exact (from J)",
        "∇m numeric (2n Jacobians)",
        *(f"{count} obstacles beyond d_i" for count in bench.OBSTACLE_COUNTS),
        "added per obstacle beyond d_i",
        "20-period scenario end to end",
        "peak memory of the process",
    ):
        assert expected in names
    assert sum(name.startswith(robot) for name in names for robot in bench.ROBOTS) == len(bench.ROBOTS)
    for row in report["rows"]:
        value = row["median"]
        if value is None:  # pink is in the bench extra, which the test setup need not install
            assert row["name"].startswith("pink") and bench.PINK_MISSING in row["note"]
            continue
        assert math.isfinite(value), row
        if row["name"] != "added per obstacle beyond d_i":  # a difference of two medians: may be ≤ 0
            assert value > 0, row
        assert row["ratio"] is None or (math.isfinite(row["ratio"]) and row["ratio"] > 0), row
    assert [t["name"] for t in report["targets"]] == list(bench.TARGETS)
    for target in report["targets"]:
        if target["met"] is None:
            assert target["name"] == "full period / pink period" and target["value"] is None
        else:
            assert isinstance(target["met"], bool) and math.isfinite(target["value"])
    table = done.stdout
    assert table.startswith("| measurement | median | ratio | note |")
    assert all(name in table for name in names)
    assert report["machine"]["cores"] and report["machine"]["cpu"] in table
