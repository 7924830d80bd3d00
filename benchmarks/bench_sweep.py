"""Sweep throughput: tasks per second of `lemsoccer sweep` with 1 and 2 workers.

Prints ``bench_sweep workers=N tasks_per_s=X task_s=T overhead_s=O`` per worker count
(T: the tasks' own time summed over their rows, so T growing with N means tasks run
slower side by side; O: the sweep's wall time beyond T / N), then
``bench_sweep speedup_2_over_1=Y target=1.8`` and the machine's 1-minute load before
and after (other jobs on a 2-core machine take the second worker's core). For
comparison, ``bench_sweep bare_processes=N tasks_per_s=X``: the same tasks split over N
plain spawned processes with no pool, no CSV and no aggregation. That is what the
cores themselves allow, and the sweep's own cost is the gap between the two. Each run is a whole fresh sweep (pool
start-up, CSV writes with fsync, aggregation; no plot) of the Fig 6 grid world,
``--param n_max=8`` (k = 2..14, all three methods; about 0.5 s of work a task), into a
temporary folder, so nothing is skipped. Rounds interleave the worker counts and the
best of each is kept, so a burst of other load on the machine hurts neither more.

    python benchmarks/bench_sweep.py                # 40 tasks per worker count, 2 rounds
    python benchmarks/bench_sweep.py --tasks 48 --engine ray
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time


def measure(workers: int, tasks: int, engine: str, n_max: int) -> tuple[float, float, float]:
    """(tasks per second, the tasks' own time summed from their rows' ``wall_s``, the
    sweep's wall time not spent in tasks: pool start, results, CSV, aggregation)."""
    from core.experiments.sweep.run import run_sweep, tasks_csv
    from core.experiments.sweep.store import TaskStore

    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        rep = run_sweep("fig6", list(range(tasks)), {"n_max": [str(n_max)]}, out=out, engine=engine,
                        workers=workers, plots=False)
        seconds = time.perf_counter() - t0
        task_s = sum(float(r["wall_s"]) for r in TaskStore(tasks_csv(out, "fig6")).latest().values())
    if rep.failed or rep.ran != tasks:
        raise SystemExit(f"bench_sweep: {len(rep.failed)} of {rep.ran} tasks failed")
    return tasks / seconds, task_s, seconds - task_s / workers


def _bare_worker(tasks) -> None:
    from core.experiments.sweep.tasks import run_task

    for task in tasks:
        run_task(task)


def measure_bare(workers: int, tasks: int, n_max: int) -> float:
    """The hardware's own ceiling: the same tasks split over ``workers`` bare processes
    (spawned, no pool, no CSV), timed from the first spawn to the last exit."""
    import multiprocessing as mp

    from core.experiments.sweep.tasks import tasks_for

    todo = tasks_for("fig6", list(range(tasks)), {"n_max": [str(n_max)]})
    ctx = mp.get_context("spawn")
    t0 = time.perf_counter()
    procs = [ctx.Process(target=_bare_worker, args=(todo[i::workers],)) for i in range(workers)]
    for pr in procs:
        pr.start()
    for pr in procs:
        pr.join()
    return tasks / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", type=int, default=40, help="tasks (seeds) per measurement (default 40)")
    p.add_argument("--workers", default="1,2", help="comma-separated worker counts (default 1,2)")
    p.add_argument("--engine", choices=("local", "ray"), default="local")
    p.add_argument("--n-max", type=int, default=8, help="largest grid of each task (default 8)")
    p.add_argument("--no-bare", dest="bare", action="store_false",
                   help="skip the bare-process ceiling (same tasks in plain processes, no sweep machinery)")
    p.add_argument("--repeat", type=int, default=2,
                   help="rounds, worker counts interleaved; the best round of each is printed (default 2)")
    args = p.parse_args()
    counts = [int(x) for x in args.workers.split(",")]
    load_before = os.getloadavg()[0]
    best: dict[int, tuple[float, float, float]] = {}
    bare: dict[int, float] = {}
    for _ in range(max(1, args.repeat)):
        for w in counts:
            best[w] = max(best.get(w, (0.0, 0.0, 0.0)), measure(w, args.tasks, args.engine, args.n_max))
            if args.bare:
                bare[w] = max(bare.get(w, 0.0), measure_bare(w, args.tasks, args.n_max))
    rates = {w: b[0] for w, b in best.items()}
    for w in counts:
        rate, task_s, overhead_s = best[w]
        print(f"bench_sweep workers={w} tasks_per_s={rate:.3f} task_s={task_s:.2f} overhead_s={overhead_s:.2f}",
              flush=True)
    if 1 in rates and 2 in rates:
        print(f"bench_sweep speedup_2_over_1={rates[2] / rates[1]:.2f} target=1.8")
    for w in bare:
        print(f"bench_sweep bare_processes={w} tasks_per_s={bare[w]:.3f}")
    if 1 in bare and 2 in bare:
        print(f"bench_sweep bare_speedup_2_over_1={bare[2] / bare[1]:.2f}")
    # other jobs on the machine take cores from the workers: the 1-minute load says how much
    print(f"bench_sweep cores={os.cpu_count()} load_before={load_before:.2f} load_after={os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
