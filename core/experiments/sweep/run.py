"""Sweeps: one experiment over seeds x a parameter grid, each point one independent task.

A *task* is ``(experiment, seed, params)``. Its result is a flat dict of numbers from
the experiment's adapter: a few lines, registered with ``@experiment``, that call the
same core function as the single command (``gridworld.search_time``, the runs of
``run_figure``, ``table2.table2`` ...) with generators built from the seed,
so the seed alone fixes the result whichever engine or worker runs it.

Top to bottom:

* the experiments: ``EXPERIMENTS`` (name -> adapter, defaults, plot kind);
* ``Task`` and ``tasks_for``: the cartesian grid of parameter values times the seeds;
  a task's id hashes its experiment, seed and *resolved* parameters (adapter defaults
  filled in), so the same task always has the same id;
* ``run_task``: runs one task in whatever process it lands in and never raises: a
  crash becomes a row with ``status=error`` and the error text;
* ``TaskStore``: the sweep's CSV, one row per finished task, appended and fsynced row
  by row, so a sweep killed at any moment keeps every row it finished; a torn last
  line is dropped on reopening. Rerunning skips the tasks whose row says ``ok``;
* ``aggregate``: mean, Student-t 95% confidence interval, std and median of every
  result over the seeds of each parameter point;
* ``run_sweep``: ties them to an engine of ``core.experiments.sweep.engines``;
* ``plot_sweep``: the experiment's plot with CI bands (matplotlib, Agg).
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

from core.experiments.sweep.engines import run_tasks
from core.experiments.sweep.plots import plot_sweep
from core.experiments.sweep.registry import PARAM_PREFIX
from core.experiments.sweep.stats import aggregate, write_aggregate
from core.experiments.sweep.store import TaskStore
from core.experiments.sweep.tasks import Task, provenance, tasks_for


# ------------------------------------------------------------------ the sweep
@dataclass
class SweepReport:
    experiment: str
    out: str
    tasks: int
    skipped: int = 0
    ran: int = 0
    failed: list[dict] = field(default_factory=list)
    seconds: float = 0.0
    csv_path: str = ""
    aggregate_path: str = ""
    plots: list[str] = field(default_factory=list)
    aggregate: list[dict] = field(default_factory=list)


def tasks_csv(out: str, experiment: str) -> str:
    return os.path.join(out, f"{experiment}_tasks.csv")


def run_sweep(experiment: str, seeds, grid: dict | None = None, out: str = "runs/sweep", engine: str = "local",
              workers: int | None = None, address: str | None = None, progress=None, plots: bool = True,
              log=None) -> SweepReport:
    """Run the tasks of ``experiment`` x ``seeds`` x ``grid`` not yet done in ``out``.

    ``progress(done, total, failed)`` is called after every finished task; ``log(text)``
    gets one line per failed task. Writes ``<experiment>_tasks.csv`` (one row per
    task), ``<experiment>_aggregate.csv`` and the CI-band plots into ``out``.
    """

    grid = dict(grid or {})
    tasks = tasks_for(experiment, seeds, grid)
    os.makedirs(out, exist_ok=True)
    store = TaskStore(tasks_csv(out, experiment))
    done = store.done()
    todo = [t for t in tasks if t.task_id not in done]
    report = SweepReport(experiment, out, len(tasks), skipped=len(tasks) - len(todo), csv_path=store.path)
    stamp = {**provenance(), "engine": engine}
    swept = [PARAM_PREFIX + name for name in grid]
    t0 = time.perf_counter()
    finished = report.skipped
    if progress:
        progress(finished, len(tasks), 0)

    def on_result(task: Task, row: dict) -> None:
        nonlocal finished
        row = {**row, **stamp}
        for name in grid:
            row[PARAM_PREFIX + name] = task.config[name]
        store.append(row)
        finished += 1
        report.ran += 1
        if row.get("status") != "ok":
            report.failed.append(row)
            if log:
                log(f"task {task.task_id} (seed {task.seed}, {_point_label(task.config, grid)}) failed: "
                    f"{row.get('error')}")
        if progress:
            progress(finished, len(tasks), len(report.failed))

    if todo:
        run_tasks(todo, on_result, engine=engine, workers=workers, address=address)
    report.seconds = time.perf_counter() - t0
    wanted = {t.task_id for t in tasks}
    rows = [r for tid, r in store.latest().items() if tid in wanted]
    report.aggregate = aggregate(rows, swept)
    report.aggregate_path = os.path.join(out, f"{experiment}_aggregate.csv")
    write_aggregate(report.aggregate_path, report.aggregate, swept)
    if plots and report.aggregate:
        report.plots = plot_sweep(experiment, report.aggregate, swept, out)
    return report


def _point_label(config: dict, grid: dict) -> str:
    return " ".join(f"{k}={config[k]}" for k in grid) or "defaults"
