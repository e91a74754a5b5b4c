"""``python -m solver tune SPEC.json --out RESULTS.(json|csv|parquet)``: the weight tuner's command.

Writes, next to RESULTS: ``RESULTS.log`` (the resumable Optuna study, a journal file; an earlier
study's ``RESULTS.db`` goes on in SQLite),
``RESULTS.best.json`` (the best settings as a scenario), ``RESULTS.pareto.png`` and
``RESULTS.importance.png``. A bad spec exits 2 with one line on stderr and writes nothing.
Ctrl-C stops after the runs in progress and still writes everything for the finished trials.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

from solver import files
from solver.errors import ScenarioError


def add_parser(commands) -> None:
    """Adds ``tune`` to the ``python -m solver`` subcommands."""
    parser = commands.add_parser(
        "tune",
        help="search the weights over scenarios (Optuna) and write the trials, figures and best settings",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("spec", help="tuning spec JSON file, or a shipped spec's name (s4-gaze, …)")
    parser.add_argument("--out", required=True, type=Path, help="trials table: .json, .csv or .parquet")
    parser.add_argument("--trials", type=int, help="trials to run now (default: the spec's trials)")
    parser.add_argument(
        "--workers", type=int, help="local worker processes (default: one per core; 0: in this process)"
    )
    parser.add_argument("--dask", metavar="SCHEDULER_ADDRESS", help="run the trials on this Dask cluster instead")
    parser.add_argument(
        "--storage",
        help="Optuna storage URL, SQLite file or journal file (*.log) to keep and resume the study "
        "(default: RESULTS with .log, or with .db where one is kept; none: memory only)",
    )
    parser.add_argument("--best", type=Path, help="best-settings scenario file (default: RESULTS with .best.json)")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _sidecar(out: Path, suffix: str) -> Path:
    return out.with_name(out.stem + suffix)


def _default_storage(out: Path) -> Path:
    """Where the study is kept without ``--storage``: a journal file next to RESULTS (a tenth of
    SQLite's cost per trial written: docs/tuning.md), or the SQLite file an earlier study left
    there, which goes on."""
    sqlite = _sidecar(out, ".db")
    return sqlite if sqlite.exists() else _sidecar(out, ".log")


def run(args) -> int:
    """Runs the ``tune`` subcommand; ScenarioError and ClusterError reach the caller (exit 2)."""
    from tqdm import tqdm

    from solver.tune import report
    from solver.tune.spec import read_spec
    from solver.tune.study import tune

    report.check_table_path(args.out)
    if args.trials is not None and args.trials < 0:
        raise ScenarioError("--trials", f"expected a non-negative number, got {args.trials}")
    if args.workers is not None and args.workers < 0:
        raise ScenarioError("--workers", f"expected a non-negative number, got {args.workers}")
    spec = read_spec(args.spec)
    total = spec.trials if args.trials is None else args.trials
    storage = None if args.storage == "none" else (args.storage or _default_storage(args.out))
    # Every file is made ready now (missing folders made): a study of hours must not end in a failed write.
    best_path = args.best or _sidecar(args.out, ".best.json")
    outputs = [(args.out, "--out"), (best_path, "--best")]
    if storage is not None and "://" not in str(storage):
        outputs.append((Path(storage), "--storage"))
    if not args.no_plots:
        outputs += [(_sidecar(args.out, suffix), "--out") for suffix in (".pareto.png", ".importance.png")]
    for path, option in outputs:
        files.output(path, option)

    stop = threading.Event()
    previous = signal.signal(signal.SIGINT, lambda *_: stop.set())
    bars = []  # made at the first trial: an error before it stays the one line on stderr

    def progress(p) -> None:
        if not bars:
            bars.append(tqdm(total=p.total, unit="trial", dynamic_ncols=True, file=sys.stderr, smoothing=0.05))
        bars[0].update(1)
        if p.best is not None:
            shown = ", ".join(f"{v:.3g}" for v in p.best.values)
            bars[0].set_postfix_str(f"front {len(p.pareto)}, pick {shown}", refresh=False)

    try:
        callback = None if args.quiet else progress
        result = tune(spec, total, callback, storage=storage, workers=args.workers, dask=args.dask, stop=stop)
    finally:
        for bar in bars:
            bar.close()
        signal.signal(signal.SIGINT, previous)

    report.write_table(result, args.out)
    written = [str(args.out)]
    if report.write_best(result, best_path):
        written.append(str(best_path))
    if not args.no_plots and result.trials:
        report.plot_pareto(result, _sidecar(args.out, ".pareto.png"))
        written.append(str(_sidecar(args.out, ".pareto.png")))
        if report.plot_importance(result, _sidecar(args.out, ".importance.png")):
            written.append(str(_sidecar(args.out, ".importance.png")))
    _print_summary(result, written)
    return 130 if result.stopped else 0


def _print_summary(result, written: list[str]) -> None:
    from solver.tune.result import settings_text

    s = result.summary()
    names = result.spec.value_names
    rate = f"{s['trials_per_minute']:.0f} trials/min" if s["trials_per_minute"] else "-"
    print(
        f"{s['study']}: {s['new_trials']} trials in {s['elapsed_s']:.1f} s ({rate}, {s['engine']}); "
        f"{s['trials']} in the study, {s['feasible']} feasible, {s['pruned']} pruned, {s['failed']} failed, "
        f"{len(result.pareto)} on the front" + (" [stopped]" if result.stopped else "")
    )

    def line(label, record) -> str:
        if record is None or record.values is None:
            return f"{label}: no feasible trial"
        values = ", ".join(f"{n} {v:.4g}" for n, v in zip(names, record.values))
        flag = (
            ""
            if record.feasible
            else " (infeasible: " + ", ".join(f"{k} {v:+.3g}" for k, v in record.constraints.items() if v > 0) + ")"
        )
        return f"{label}: {values}{flag}"

    print(line("hand-set", result.baseline))
    print(line(f"tuned (trial {result.best.number})" if result.best else "tuned", result.best))
    if result.best is not None:
        print("settings: " + settings_text(result.best.params))
    print("wrote " + ", ".join(written) + (f"; study kept in {result.storage}" if result.storage else ""))
