"""``python -m solver bench``: where a controller period's time goes, measured against pink and PlaCo.

Everything runs in one process, closed loop as ``python -m solver run`` does it. Each number
is a median over every period of every repetition, and each ratio is between two medians of
the same run; the repetitions of the configurations compared are interleaved, so that the
load of the machine weighs on both sides alike. PlaCo is the exception to one process: it pins
an older Pinocchio than ours, so it runs in its own virtualenv (``.venv-peers``, which ``make
bench`` sets up), in a subprocess per repetition, still interleaved. This is a benchmark, not a
test: its numbers depend on the machine, and no test asserts them.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin
import proxsuite

import solver.kinematics
import solver.terms.collision
import solver.terms.human
import solver.terms.manipulability
from solver import compiled, runner, scenario
from solver.controller import Controller
from solver.kinematics import KinematicState, _gram_solve, manipulability_gradient, numeric_manipulability_gradient
from solver.qp import QpSolver
from solver.robots import BUILT_IN, load_robot

DT = 0.01
OBSTACLE_COUNTS = (0, 1, 4, 16, 64)
ROBOTS = ("baxter_right", "panda", "baxter_both")
# Five spheres around the path of the full period, offsets from the start EE position [m]:
# two that the arm passes within d_i of, three out of reach.
SPHERES = ((0.33, 0.12, 0.28), (0.08, 0.31, 0.2), (0.5, -0.4, 0.0), (-0.4, -0.4, 0.3), (0.0, 0.0, -0.5))
FAR = 2.0  # [m] from the start EE: spheres on this ring stay beyond d_i
PINK_MISSING = "pin-pink is not installed (pip install -e '.[bench]')"
ROOT = Path(__file__).resolve().parent.parent
PEERS_PYTHON = ROOT / ".venv-peers" / "bin" / "python"
PLACO_SCRIPT = Path(__file__).resolve().parent / "peers" / "placo_bench.py"
PLACO_MISSING = "no PlaCo: .venv-peers is not set up (make bench sets it up)"
# The peer script's variants, as the table names them.
# The peer script's variants (solver/peers/placo_bench.py): each task on the arm's own model and
# on the whole robot with the other joints masked, the two set-ups PlaCo's users choose between.
PLACO_VARIANTS = {
    "frame": "PlaCo: frame task, joint + velocity limits",
    "manipulability": "PlaCo: frame + manipulability task, joint + velocity limits",
    "frame, whole robot": "PlaCo, whole robot, other joints masked: frame task",
    "manipulability, whole robot": "PlaCo, whole robot, other joints masked: frame + manipulability task",
}
PLACO_MANIPULABILITY = ("manipulability", "manipulability, whole robot")  # judged against the faster
# A person facing the arm, 0.8 m in front of the start EE (offsets [m]; 0.46 m from the arm at the
# closest): a full body, nine parts.
BODY = {
    "head": (0.8, 0.4, 0.3),
    "neck": (0.8, 0.4, 0.13),
    "pelvis": (0.8, 0.4, -0.37),
    "shoulder_left": (0.8, 0.6, 0.08),
    "elbow_left": (0.75, 0.65, -0.2),
    "wrist_left": (0.55, 0.6, -0.27),
    "shoulder_right": (0.8, 0.2, 0.08),
    "elbow_right": (0.75, 0.15, -0.2),
    "wrist_right": (0.55, 0.2, -0.27),
}
TARGETS = {
    "full period / pink period": ("≤", 1 / 3),
    "with the body / full period": ("≤", 1.2),
    "numeric / exact gradient": ("≥", 20.0),
    "added per obstacle beyond d_i [µs]": ("≤", 3.0),
    "600-period scenario [s]": ("<", 0.2),
    "s4-gaze run, 600 periods [ms]": ("≤", 30.0),
    "s4-gaze on the MuJoCo plant / kinematic run": ("≤", 5.0),
    "end to end per period / PlaCo frame + manipulability": ("≤", 1.0),
    "from outside per period / PlaCo frame + manipulability": ("≤", 1.0),
}
S4 = "s4-gaze"  # the shipped scenario timed end to end (600 periods)
OUTSIDE = 20  # the run timed from outside lasts this many times the bench's periods (12,000 for 600)


def bench_scenario(
    robot: str = "baxter_right",
    periods: int = 600,
    relaxed: bool = True,
    spheres: list[list[float]] | None = None,
    body: bool = False,
    ssm: bool = False,
    **manipulability,
) -> dict:
    """The full period's scenario: tracking, joint dampers, spheres, manipulability, quadratic gaze.

    Args:
        robot: a built-in robot.
        periods: the trajectory lasts ``periods`` control periods.
        relaxed: relaxation on (docs/method.md §5) or strict tracking.
        spheres: sphere centres [m] (radius 5 cm); default the five of :data:`SPHERES`.
        body: the person has the nine-part :data:`BODY` (an obstacle for every robot capsule,
            docs/method.md §9), not only the head sphere.
        ssm: speed and separation monitoring on (docs/method.md §10).
        manipulability: overrides of the manipulability section (``gradient``, ``order``).
    """
    q0 = np.array(BUILT_IN[robot].q_home)
    p0 = load_robot(robot).ee_pose(q0).translation
    if spheres is None:
        spheres = [(p0 + offset).tolist() for offset in SPHERES]
    human = {
        "eye": (p0 + [0.8, 0.4, 0.3]).tolist(),
        "gaze": [-1.0, -0.2, -0.4],
        "beta": 1000.0,
        "approach": "quadratic",
    }
    if body:
        human["body"] = {name: (p0 + offset).tolist() for name, offset in BODY.items()}
    return {
        "name": f"bench-{robot}",
        "robot": robot,
        "q0": q0.tolist(),
        "dt": DT,
        "trajectory": {"duration": periods * DT, "goal": {"offset": [0.1, 0.0, 0.1]}},
        "manipulability": {"alpha": 5000.0, "order": 1, "gradient": "analytic"} | manipulability,
        "human": human,
        "ssm": {"enabled": ssm},
        "relaxation": {"enabled": relaxed, "t_rho": min(1.0, periods * DT / 4), "q_low": 0.1},
        "obstacles": [
            {"id": f"ball{i}", "shape": "sphere", "center": c, "radius": 0.05} for i, c in enumerate(spheres)
        ],
    }


def far_spheres(robot: str, count: int) -> list[list[float]]:
    """``count`` sphere centres on a ring of radius :data:`FAR` about the start EE [m]."""
    p0 = load_robot(robot).ee_pose(np.array(BUILT_IN[robot].q_home)).translation
    angles = np.linspace(0, 2 * np.pi, count, endpoint=False)
    return [(p0 + FAR * np.array([np.cos(a), np.sin(a), 0.0])).tolist() for a in angles]


def periods_us(data: dict) -> tuple[list[float], dict]:
    """Runs ``data`` like ``python -m solver run``; the controller periods [µs] and the result."""
    result = runner.run(scenario.validate(data))
    return result["solve_time_us"][:-1], result


def run_s(data: dict) -> float:
    """The time [s] of ``python -m solver run``'s work once the process is up: validate and run."""
    start = time.perf_counter()
    runner.run(scenario.validate(data))
    return time.perf_counter() - start


def outside_s(data: dict) -> float:
    """The wall time [s] of ``python -m solver run`` on ``data`` in a new process, its result file
    written (on the compiled path, as a user runs it)."""
    environment = {key: value for key, value in os.environ.items() if key != "COBOT_BACKEND"}
    with tempfile.TemporaryDirectory() as directory:
        path, out = Path(directory) / "scenario.json", Path(directory) / "result.json"
        path.write_text(json.dumps(data))
        command = [sys.executable, "-m", "solver", "run", str(path), "--out", str(out)]
        start = time.perf_counter()
        subprocess.run(command, check=True, capture_output=True, cwd=ROOT, env=environment)
        return time.perf_counter() - start


def one_period(data: dict) -> dict:
    """``data`` with a trajectory of one period: its run is the start-up and one period."""
    return {**data, "trajectory": {**data["trajectory"], "duration": data.get("dt", DT)}}


@contextlib.contextmanager
def python_path():
    """Controllers made inside run the Python period, not the compiled one (solver/compiled.py)."""
    saved = os.environ.get("COBOT_BACKEND")
    os.environ["COBOT_BACKEND"] = "python"
    try:
        yield
    finally:
        if saved is None:
            del os.environ["COBOT_BACKEND"]
        else:
            os.environ["COBOT_BACKEND"] = saved


# The functions each phase of the Python period spends its time in, by where the controller finds them.
PHASES = {
    "kinematics": [(KinematicState, "__init__")],
    "distances": [(solver.terms.collision, "robot_pairs")],
    "gradients": [
        (solver.kinematics, "_gram_solve"),
        (solver.kinematics, "manipulability_gradient"),
        (solver.terms.manipulability, "numeric_manipulability_gradient"),
        (solver.terms.manipulability, "manipulability_hessian"),
        (KinematicState, "point_jacobians"),
        (solver.terms.human, "closest_gaze_point"),
    ],
    "QP solve": [(QpSolver, "solve")],
}


@dataclass
class PhaseClock:
    """Time spent per period in each phase's functions, which it wraps while in use.

    Only the outermost wrapped call counts, so a phase function calling another (the Hessian
    calls the gradient) is not counted twice. The time of the period that no phase claims is
    the QP assembly: the terms' blocks, their stacking and the controller's checks.
    """

    periods: list[dict[str, float]] = field(default_factory=list)
    _current: dict[str, float] = field(default_factory=lambda: defaultdict(float))
    _depth: int = 0

    def __enter__(self) -> PhaseClock:
        self._saved = [(owner, name, getattr(owner, name)) for targets in PHASES.values() for owner, name in targets]
        for phase, targets in PHASES.items():
            for owner, name in targets:
                setattr(owner, name, self._timed(getattr(owner, name), phase))
        self._saved.append((Controller, "step", Controller.step))
        Controller.step = self._period(Controller.step)
        return self

    def __exit__(self, *exc) -> None:
        for owner, name, original in self._saved:
            setattr(owner, name, original)

    def _timed(self, function, phase: str):
        @functools.wraps(function)
        def timed(*args, **kwargs):
            if self._depth:
                return function(*args, **kwargs)
            self._depth += 1
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                self._current[phase] += (time.perf_counter() - start) * 1e6
                self._depth -= 1

        return timed

    def _period(self, step):
        @functools.wraps(step)
        def period(controller, q, period):
            self._current = defaultdict(float)
            command = step(controller, q, period)
            phases = dict(self._current)
            phases["QP assembly"] = command.solve_time_us - sum(phases.values())
            self.periods.append({"period": command.solve_time_us, **phases})
            return command

        return period

    def medians(self) -> dict[str, float]:
        names = ["kinematics", "distances", "gradients", "QP assembly", "QP solve", "period"]
        return {name: float(np.median([p.get(name, 0.0) for p in self.periods])) for name in names}


def pink_periods_us(data: dict) -> list[float]:
    """pink on the same arm and trajectory: a frame task and a posture task, solved by ProxQP.

    A period is what our controller's is: the kinematics at q, the target, and the solve.
    Empty when pin-pink (the ``bench`` extra) is not installed.
    """
    try:
        import pink
        from pink.tasks import FrameTask, PostureTask
    except ImportError:
        return []

    robot = load_robot(data["robot"])
    q = np.array(data["q0"])
    trajectory = runner.trajectory_from_spec(robot.ee_pose(q), data["trajectory"])
    configuration = pink.Configuration(robot.model, robot.model.createData(), q)
    frame_task = FrameTask(robot.ee_frame, position_cost=1.0, orientation_cost=1.0)
    posture_task = PostureTask(cost=1e-3)
    posture_task.set_target(q)
    times = []
    for k in range(int(round(trajectory.duration / DT))):
        start = time.perf_counter()
        configuration.update(q)
        frame_task.set_target(trajectory.sample((k + 1) * DT))
        qd = pink.solve_ik(configuration, [frame_task, posture_task], DT, solver="proxqp")
        times.append((time.perf_counter() - start) * 1e6)
        q = q + DT * qd
    return times


def placo_spec(data: dict) -> dict:
    """What the PlaCo peer script reads: the URDF, the arm, q0, dt and the target of every period.

    The targets are our trajectory's samples, as :func:`pink_periods_us` sets them, so PlaCo
    follows the same move from the same start; ``start`` is our hand's pose at q0, which the
    script compares with its own model's.
    """
    robot = load_robot(data["robot"])
    q = np.array(data["q0"])
    start = robot.ee_pose(q)
    trajectory = runner.trajectory_from_spec(start, data["trajectory"])
    periods = int(round(trajectory.duration / DT))
    return {
        "urdf": str(robot.urdf_path),
        "joints": robot.joint_names,
        "frame": robot.ee_frame,
        "q0": q.tolist(),
        "dt": DT,
        "targets": [trajectory.sample((k + 1) * DT).homogeneous.tolist() for k in range(periods)],
        "start": start.homogeneous.tolist(),
    }


def placo_run(data: dict, python: Path = PEERS_PYTHON, script: Path = PLACO_SCRIPT, timeout: float = 600.0) -> dict:
    """One run of the PlaCo peer script with the peers' Python on ``data``'s arm and trajectory.

    Returns ``placo`` (its version), ``start_error`` (its hand's distance from ours at q0 [m],
    or None) and ``periods`` (per variant of :data:`PLACO_VARIANTS`, the period times [µs]), or
    ``{"error": why}`` when it could not be measured.
    """
    if not Path(python).exists():
        return {"error": PLACO_MISSING}
    try:
        done = subprocess.run(
            [str(python), str(script)],
            input=json.dumps(placo_spec(data)),
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        return {"error": f"the PlaCo peer script ran over {timeout:.0f} s"}
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or [f"exit status {done.returncode}"])[-1]
        return {"error": f"the PlaCo peer script failed: {last}"}
    try:
        report = json.loads(done.stdout)
        periods = {v: [float(t) for t in report["variants"][v]["periods_us"]] for v in PLACO_VARIANTS}
    except (ValueError, TypeError, KeyError):
        return {"error": "the PlaCo peer script printed no report"}
    if not all(periods.values()):
        return {"error": "the PlaCo peer script timed no period"}
    return {"placo": str(report.get("placo", "?")), "start_error": report.get("start_error"), "periods": periods}


def peer_rows(placo_runs: list[dict], relaxed: float) -> list[dict]:
    """The PlaCo rows: medians over every period of every run of :func:`placo_run`.

    Args:
        placo_runs: the runs, one per repetition; one that failed makes the rows "not measured".
        relaxed: our full period's median [µs], for the ratio.
    """
    errors = [run["error"] for run in placo_runs if "error" in run]
    if errors or not placo_runs:
        why = errors[0] if errors else "no run"
        return [make_row(name, None, note=f"not measured: {why}") for name in PLACO_VARIANTS.values()]
    rows = []
    for variant, name in PLACO_VARIANTS.items():
        median = float(np.median([t for run in placo_runs for t in run["periods"][variant]]))
        note = f"ratio: full period / PlaCo; PlaCo {placo_runs[0]['placo']} in .venv-peers"
        start_error = placo_runs[0]["start_error"]
        if isinstance(start_error, float) and start_error > 1e-6:
            note += f"; its hand starts {start_error:.2g} m from ours"
        rows.append(make_row(name, median, ratio=relaxed / median, note=note))
    return rows


def gradient_us(robot_name: str, configurations: np.ndarray) -> tuple[float, float]:
    """Medians [µs] of the exact ∇m from J (with its Cholesky solve) and of the numeric one."""
    robot = load_robot(robot_name)
    exact, numeric = [], []
    for q in configurations:
        J = KinematicState(robot, q).J
        start = time.perf_counter()
        manipulability_gradient(J, *_gram_solve(J))
        middle = time.perf_counter()
        numeric_manipulability_gradient(robot, q)
        exact.append((middle - start) * 1e6)
        numeric.append((time.perf_counter() - middle) * 1e6)
    return float(np.median(exact)), float(np.median(numeric))


def machine() -> dict[str, str]:
    """What the numbers were measured on."""
    model = platform.processor()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        names = [line.split(":", 1)[1].strip() for line in cpuinfo.read_text().splitlines() if "model name" in line]
        model = names[0] if names else model
    return {
        "cpu": model,
        "cores": str(os.cpu_count()),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "pinocchio": pin.__version__,
        "proxsuite": proxsuite.__version__,
    }


def make_row(name: str, median: float | None, unit: str = "µs", ratio: float | None = None, note: str = "") -> dict:
    """A row of the table: a median [unit], its ratio to another median, and a note."""
    return {"name": name, "median": median, "unit": unit, "ratio": ratio, "note": note}


def run(repeat: int = 5, periods: int = 600) -> dict:
    """Runs every measurement; returns the table's rows, the targets and the machine.

    Args:
        repeat: repetitions of each closed-loop run (interleaved between configurations).
        periods: control periods per run (600 = the 6 s scenario).
    """
    rows: list[dict] = []

    def row(name: str, median: float | None, unit: str = "µs", ratio: float | None = None, note: str = "") -> None:
        rows.append(make_row(name, median, unit, ratio, note))

    full = bench_scenario(periods=periods)
    person = {
        "body": bench_scenario(periods=periods, body=True),
        "ssm": bench_scenario(periods=periods, body=True, ssm=True),
    }
    variants = {
        "relaxed": full,
        "strict": bench_scenario(periods=periods, relaxed=False),
        "numeric": bench_scenario(periods=periods, gradient="numeric"),
        "second order": bench_scenario(periods=periods, order=2),
        **person,
    }
    samples: dict[str, list[float]] = defaultdict(list)
    clock = PhaseClock()
    scenario_s, configurations, fallbacks = [], [], 0
    placo_runs: list[dict] = []
    s4 = scenario.read(S4).data
    s4_s: dict[str, list[float]] = defaultdict(list)
    outside = {**s4, "trajectory": {**s4["trajectory"], "duration": OUTSIDE * periods * s4.get("dt", DT)}}
    for _ in range(repeat):
        for name, data in variants.items():
            start = time.perf_counter()
            times, result = periods_us(data)
            if name == "relaxed":
                scenario_s.append(time.perf_counter() - start)
                configurations, fallbacks = result["q"][:-1], result["summary"]["fallbacks"]
            samples[name] += times
        samples["pink"] += pink_periods_us(full)
        placo_runs.append(placo_run(full))
        with python_path():
            samples["python"] += periods_us(full)[0]
            for name, data in person.items():
                samples[f"python {name}"] += periods_us(data)[0]
        with clock, python_path():  # the phases are the Python period's functions
            periods_us(full)
        for path in ("compiled", "python"):
            with python_path() if path == "python" else contextlib.nullcontext():
                s4_s[path].append(run_s(s4))
                s4_s[f"{path}, one period"].append(run_s(one_period(s4)))
        plant = {**s4, "plant": {"kind": "mujoco"}}  # each period the controller, then 10 physics steps
        s4_s["mujoco"].append(run_s(plant))
        s4_s["mujoco, one period"].append(run_s(one_period(plant)))
        s4_s["outside"].append(outside_s(outside))
        s4_s["outside, one period"].append(outside_s(one_period(s4)))
    relaxed = float(np.median(samples["relaxed"]))
    pink_us = float(np.median(samples["pink"])) if samples["pink"] else None
    split = clock.medians()
    row("full period, relaxed", relaxed, note=f"{fallbacks} fallback periods of {periods}")
    python_us = float(np.median(samples["python"]))
    row("  the same on the Python path", python_us, ratio=python_us / relaxed, note="ratio: Python / compiled period")
    for phase in ("kinematics", "distances", "gradients", "QP assembly", "QP solve"):
        row(f"  {phase}", split[phase], ratio=split[phase] / split["period"], note="share of the Python period")
    row("full period, strict", float(np.median(samples["strict"])), ratio=float(np.median(samples["strict"])) / relaxed)
    body_us = float(np.median(samples["body"]))
    for name, label in (
        ("body", "with a 9-part body as obstacles"),
        ("ssm", "with the body and speed and separation monitoring"),
    ):
        value, python_value = float(np.median(samples[name])), float(np.median(samples[f"python {name}"]))
        note = "ratio to the full period (the head sphere only)"
        row(f"full period {label}", value, ratio=value / relaxed, note=note)
        row(
            "  the same on the Python path",
            python_value,
            ratio=python_value / value,
            note="ratio: Python / compiled period",
        )
    for name, label in (
        ("numeric", "with the papers' numeric gradient"),
        ("second order", "with the second-order term"),
    ):
        value = float(np.median(samples[name]))
        row(f"full period {label}", value, ratio=value / relaxed, note="ratio to the full period")
    if pink_us is None:
        row("pink: frame + posture task, ProxQP", None, note=f"not measured: {PINK_MISSING}")
    else:
        row("pink: frame + posture task, ProxQP", pink_us, ratio=relaxed / pink_us, note="ratio: full period / pink")
    rows.extend(peer_rows(placo_runs, relaxed))
    s4_ms = {path: float(np.median(times)) * 1e3 for path, times in s4_s.items()}
    steps = int(round(s4["trajectory"]["duration"] / s4.get("dt", DT)))
    per_period = {
        path: (s4_ms[path] - s4_ms[f"{path}, one period"]) * 1e3 / (steps - 1)
        for path in ("compiled", "python", "mujoco")
    }
    placo_medians = [r["median"] for r in rows if r["name"] in (PLACO_VARIANTS[v] for v in PLACO_MANIPULABILITY)]
    placo_us = None if None in placo_medians or not placo_medians else min(placo_medians)
    row(f"{S4} run, {steps} periods, end to end", s4_ms["compiled"], unit="ms", note="validate + run + result rows")
    row("  on the Python path", s4_ms["python"], unit="ms", ratio=s4_ms["python"] / s4_ms["compiled"])
    plant_ratio = s4_ms["mujoco"] / s4_ms["compiled"]
    row("  on the MuJoCo plant", s4_ms["mujoco"], unit="ms", ratio=plant_ratio, note="ratio: plant / kinematic run")
    row(
        "  a period on the MuJoCo plant, end to end",
        per_period["mujoco"],
        ratio=per_period["mujoco"] / per_period["compiled"],
        note="the controller's step, 10 physics steps, the result rows",
    )
    row(
        "  end to end per period",
        per_period["compiled"],
        ratio=None if placo_us is None else per_period["compiled"] / placo_us,
        note=f"({steps} − 1 period runs) / {steps - 1}; ratio: ours / PlaCo frame + manipulability (its faster set-up)",
    )
    row(
        "  per period on the Python path",
        per_period["python"],
        ratio=per_period["python"] / per_period["compiled"],
        note="ratio: Python / compiled",
    )
    long_steps = OUTSIDE * periods
    outside_us = (s4_ms["outside"] - s4_ms["outside, one period"]) * 1e3 / (long_steps - 1)
    row(
        "  per period from outside",
        outside_us,
        ratio=None if placo_us is None else outside_us / placo_us,
        note=f"python -m solver run, result file written: ({long_steps} − 1 period runs) / {long_steps - 1}; "
        "ratio: ours / PlaCo frame + manipulability",
    )
    exact_us, numeric_us = gradient_us("baxter_right", np.array(configurations))
    row("∇m exact (from J), Python", exact_us)
    row("∇m numeric (2n Jacobians), Python", numeric_us, ratio=numeric_us / exact_us, note="ratio: numeric / exact")
    exact_core, numeric_core = compiled.gradient_times(load_robot("baxter_right"), np.array(configurations))
    row("∇m exact (from J), in the core", exact_core)
    row(
        "∇m numeric (2n Jacobians), in the core",
        numeric_core,
        ratio=numeric_core / exact_core,
        note="ratio: numeric / exact",
    )

    by_count: dict[int, list[float]] = defaultdict(list)
    by_robot: dict[str, list[float]] = defaultdict(list)
    for _ in range(repeat):
        for count in OBSTACLE_COUNTS:
            by_count[count] += periods_us(bench_scenario(periods=periods, spheres=far_spheres("baxter_right", count)))[
                0
            ]
        for name in ROBOTS:
            by_robot[name] += periods_us(bench_scenario(name, periods=periods))[0]
    base = float(np.median(by_count[0]))
    for count in OBSTACLE_COUNTS:
        value = float(np.median(by_count[count]))
        row(f"{count} obstacles beyond d_i", value, ratio=value / base, note="ratio to 0 obstacles")
    per_obstacle = (float(np.median(by_count[OBSTACLE_COUNTS[-1]])) - base) / OBSTACLE_COUNTS[-1]
    row("added per obstacle beyond d_i", per_obstacle, note="(64 − 0 obstacles) / 64")
    first = float(np.median(by_robot[ROBOTS[0]]))
    for name in ROBOTS:
        value = float(np.median(by_robot[name]))
        robot = load_robot(name)
        row(
            f"{name}: {robot.nv} joints, {len(robot.ee_frames)} EE task(s)",
            value,
            ratio=value / first,
            note=f"ratio to {ROBOTS[0]}",
        )
    scenario_median = float(np.median(scenario_s))
    row(f"{periods}-period scenario end to end", scenario_median, unit="s", note="validate + run, with the metrics")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux
    row("peak memory of the process", peak, unit="MiB", note="max RSS, pink and every robot loaded")

    measured = {
        "full period / pink period": None if pink_us is None else relaxed / pink_us,
        "with the body / full period": body_us / relaxed,
        "numeric / exact gradient": numeric_core / exact_core,
        "added per obstacle beyond d_i [µs]": per_obstacle,
        "600-period scenario [s]": scenario_median * 600 / periods,
        "s4-gaze run, 600 periods [ms]": s4_ms["compiled"],
        "s4-gaze on the MuJoCo plant / kinematic run": plant_ratio,
        "end to end per period / PlaCo frame + manipulability": None
        if placo_us is None
        else per_period["compiled"] / placo_us,
        "from outside per period / PlaCo frame + manipulability": None if placo_us is None else outside_us / placo_us,
    }
    targets = []
    for name, (sign, bound) in TARGETS.items():
        value = measured[name]
        met = (
            None
            if value is None
            else value <= bound
            if sign == "≤"
            else value >= bound
            if sign == "≥"
            else value < bound
        )
        targets.append({"name": name, "value": value, "target": f"{sign} {bound:.3g}", "met": met})
    return {"machine": machine(), "repeat": repeat, "periods": periods, "rows": rows, "targets": targets}


def format_table(report: dict) -> str:
    """The report as Markdown tables: measurements, then targets."""
    lines = ["| measurement | median | ratio | note |", "|---|---:|---:|---|"]
    for r in report["rows"]:
        digits = 3 if r["unit"] == "s" else 1
        median = "—" if r["median"] is None else f"{r['median']:.{digits}f} {r['unit']}"
        ratio = "" if r["ratio"] is None else f"{r['ratio']:.2f}"
        lines.append(f"| {r['name']} | {median} | {ratio} | {r['note']} |")
    lines += ["", "| target | measured | wanted | met |", "|---|---:|---:|---|"]
    for t in report["targets"]:
        value = "—" if t["value"] is None else f"{t['value']:.3g}"
        met = "not measured" if t["met"] is None else "yes" if t["met"] else "no"
        lines.append(f"| {t['name']} | {value} | {t['target']} | {met} |")
    m = report["machine"]
    lines += [
        "",
        f"{m['cpu']}, {m['cores']} cores; Python {m['python']}, numpy {m['numpy']}, "
        f"Pinocchio {m['pinocchio']}, ProxSuite {m['proxsuite']}; "
        f"{report['repeat']} repetitions of {report['periods']} periods.",
    ]
    return "\n".join(lines)


def main(repeat: int, periods: int, json_path: Path | None) -> int:
    report = run(repeat, periods)
    print(format_table(report))
    if json_path:
        json_path.write_text(json.dumps(report, indent=2))
    return 0
