"""`lemsoccer sweep EXPERIMENT`: one experiment over many seeds and a parameter grid.

Each (seed, parameter point) is one task that runs the same core code as the single
command; tasks run in a process pool here (--engine local) or on Ray (--engine ray,
on a cluster with --address). Into --out go EXPERIMENT_tasks.csv (one row per task,
with provenance), EXPERIMENT_aggregate.csv (mean and 95% CI per parameter point and
result) and EXPERIMENT_ci.png (the experiment's plot with CI bands). Rerunning the
same sweep into the same --out runs only the tasks not yet done; a task that fails is
reported and the others go on.

Examples:
  lemsoccer sweep fig6 --seeds 0..19 --param n_max=8
  lemsoccer sweep fig8 --seeds 0..9 --param steps=200000 --param fields=64 --param alpha=0.05,0.1
  lemsoccer sweep fig6 --seeds 0..99 --engine ray --address auto
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time


def register(subparsers) -> None:
    from core.experiments.sweep.engines import ENGINES
    from core.experiments.sweep.registry import EXPERIMENTS

    p = subparsers.add_parser(
        "sweep", help="run an experiment over seeds x parameter grid (process pool or Ray), resumable",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("experiment", choices=list(EXPERIMENTS), metavar="EXPERIMENT",
                   help="; ".join(f"{e.name}: {e.help}" for e in EXPERIMENTS.values()))
    p.add_argument("--seeds", default="0..9", help="seeds, e.g. 0..99 (inclusive), 0,3,7 or 0..4,10 (default 0..9)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=V1,V2",
                   help="values of one parameter (repeatable: the grid is their product); "
                        "--list-params shows an experiment's parameters and defaults")
    p.add_argument("--engine", choices=ENGINES, default="local", help="local process pool (default) or ray")
    p.add_argument("--address", default=None, help="Ray cluster address (auto, host:6379, ray://host:10001)")
    p.add_argument("--workers", type=int, default=None,
                   help="local: worker processes (default: this machine's cores); ray: CPUs of the local Ray "
                        "it starts, or tasks in flight on a cluster")
    p.add_argument("--out", default=None, help="folder for the CSVs and the plot (default runs/sweep-EXPERIMENT)")
    p.add_argument("--no-plot", action="store_true", help="skip the CI-band plot")
    p.add_argument("--list-params", action="store_true", help="print the experiment's parameters and exit")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="last stdout line: JSON report")
    p.set_defaults(func=run)


def progress_bar(stream=sys.stderr):
    """A one-line bar over tasks; on a non-terminal, a line every 5 s and at the end."""
    t0 = time.perf_counter()
    tty = stream.isatty()
    state = {"last": 0.0, "start_done": None}

    def show(done: int, total: int, failed: int) -> None:
        now = time.perf_counter()
        if state["start_done"] is None:
            state["start_done"] = done
        if not tty and done < total and now - state["last"] < 5.0:
            return
        state["last"] = now
        ran = done - state["start_done"]
        el = now - t0
        rate = ran / el if el > 0 else 0.0
        eta = (total - done) / rate if rate > 0 else math.nan
        frac = done / total if total else 1.0
        bar = "#" * int(30 * frac)
        text = (f"[{bar:<30}] {done}/{total} tasks, {failed} failed, {rate:.2f} tasks/s"
                + (f", eta {eta:.0f} s" if math.isfinite(eta) and done < total else ""))
        stream.write(("\r" + text + "  ") if tty else text + "\n")
        if tty and done >= total:
            stream.write("\n")
        stream.flush()

    return show


def _grid(args) -> dict:
    from core.experiments.sweep.tasks import parse_param

    grid: dict = {}
    for text in args.param:
        name, values = parse_param(text)
        if name in grid:
            raise ValueError(f"--param {name} given twice")
        grid[name] = values
    return grid


_HIDDEN = ("/curve_", "/ci95_lo", "/ci95_hi", "/episodes", "/paper_", "_censored_k")
# the paper's figure beside ours; it counts steps of 33 ms (core/experiments/controllers.py), our mean_time_steps.
# delay: the paper's sentence has two readings, A and B (core/experiments/robustness.py)
_PAPER = {"/success": (("/paper_success", ""), ("/paper_success_a", " (A)"), ("/paper_success_b", " (B)")),
          "/mean_time_steps": (("/paper_steps", ""),),
          "/shift1_step": (("/paper_shift1_step", ""),), "/shift2_step": (("/paper_shift2_step", ""),)}


def _table(report, swept: list[str]) -> list[str]:
    """Mean and 95% CI of the headline results per point (all of them are in the CSVs),
    with the paper's figure where the adapter carries one."""
    lines = []
    label = None
    by_key = {(rec["config"], rec["metric"]): rec for rec in report.aggregate}
    for rec in report.aggregate:
        metric = rec["metric"]
        if any(h in metric for h in _HIDDEN):
            continue
        point = " ".join(f"{c[len('param_'):]}={rec[c]}" for c in swept) or "defaults"
        if point != label:
            label = point
            lines.append(f"-- {point} ({rec['seeds']} seeds)")
        ci = f"[{rec['ci95_low']:.4g}, {rec['ci95_high']:.4g}]" if rec["n"] > 1 else "[-]"
        paper = ""
        for suffix, refs in _PAPER.items():
            if metric.endswith(suffix):
                for ref_suffix, tag in refs:
                    ref = by_key.get((rec["config"], metric[: -len(suffix)] + ref_suffix))
                    if ref and math.isfinite(ref["mean"]):
                        paper += f"  paper{tag} {ref['mean']:.4g}"
        lines.append(f"  {metric:<28} {rec['mean']:>12.4g}  95% CI {ci:<26} n={rec['n']}{paper}")
    return lines


def run(args) -> int:
    from core.experiments.sweep.registry import PARAM_PREFIX, get_experiment
    from core.experiments.sweep.run import run_sweep
    from core.experiments.sweep.tasks import parse_seeds

    exp = get_experiment(args.experiment)
    if args.list_params:
        for name, value in exp.defaults.items():
            print(f"{name} = {value!r}")
        return 0
    seeds = parse_seeds(args.seeds)
    grid = _grid(args)
    if args.workers is not None and args.workers < 1:
        raise ValueError("--workers must be at least 1")
    out = args.out or f"runs/sweep-{args.experiment}"
    report = run_sweep(args.experiment, seeds, grid, out=out, engine=args.engine, workers=args.workers,
                       address=args.address, progress=None if args.quiet else progress_bar(),
                       plots=not args.no_plot, log=lambda msg: print(msg, file=sys.stderr, flush=True))
    swept = [PARAM_PREFIX + n for n in grid]
    print(f"sweep {args.experiment}: {report.tasks} tasks, {report.skipped} already done, {report.ran} run "
          f"({len(report.failed)} failed) in {report.seconds:.1f} s with --engine {args.engine}")
    for line in _table(report, swept):
        print(line)
    for row in report.failed:
        print(f"FAILED task {row['task_id']} seed {row['seed']}: {row.get('error')}")
    print(f"wrote {report.csv_path}, {report.aggregate_path}" + "".join(f", {p}" for p in report.plots))
    if args.json:
        print(json.dumps({"experiment": report.experiment, "tasks": report.tasks, "skipped": report.skipped,
                          "ran": report.ran, "failed": len(report.failed), "seconds": round(report.seconds, 3),
                          "csv": report.csv_path, "aggregate": report.aggregate_path, "plots": report.plots}))
    return 1 if report.failed else 0
