"""Sweep throughput: tasks per second of `lemsoccer sweep` with 1 and 2 workers.

Prints ``bench_sweep workers=N tasks_per_s=X`` per worker count, then
``bench_sweep speedup_2_over_1=Y target=1.8``. Each run is a whole fresh sweep (pool
start-up, CSV writes with fsync, aggregation; no plot) of the Fig 6 grid world,
``--param n_max=8`` (k = 2..14, all three methods; about 0.5 s of work a task), into a
temporary folder, so nothing is skipped. Rounds interleave the worker counts and the
best of each is kept, so a burst of other load on the machine hurts neither more.

    python benchmarks/bench_sweep.py                # 40 tasks per worker count, 2 rounds
    python benchmarks/bench_sweep.py --tasks 48 --engine ray
"""
from __future__ import annotations

import argparse
import tempfile
import time


def measure(workers: int, tasks: int, engine: str, n_max: int) -> float:
    from core.sweep import run_sweep

    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        rep = run_sweep("fig6", list(range(tasks)), {"n_max": [str(n_max)]}, out=out, engine=engine,
                        workers=workers, plots=False)
        seconds = time.perf_counter() - t0
    if rep.failed or rep.ran != tasks:
        raise SystemExit(f"bench_sweep: {len(rep.failed)} of {rep.ran} tasks failed")
    return tasks / seconds


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", type=int, default=40, help="tasks (seeds) per measurement (default 40)")
    p.add_argument("--workers", default="1,2", help="comma-separated worker counts (default 1,2)")
    p.add_argument("--engine", choices=("local", "ray"), default="local")
    p.add_argument("--n-max", type=int, default=8, help="largest grid of each task (default 8)")
    p.add_argument("--repeat", type=int, default=2,
                   help="rounds, worker counts interleaved; the best round of each is printed (default 2)")
    args = p.parse_args()
    counts = [int(x) for x in args.workers.split(",")]
    best: dict[int, float] = {}
    for _ in range(max(1, args.repeat)):
        for w in counts:
            best[w] = max(best.get(w, 0.0), measure(w, args.tasks, args.engine, args.n_max))
    rates = best
    for w in counts:
        print(f"bench_sweep workers={w} tasks_per_s={rates[w]:.3f}", flush=True)
    if 1 in rates and 2 in rates:
        print(f"bench_sweep speedup_2_over_1={rates[2] / rates[1]:.2f} target=1.8")


if __name__ == "__main__":
    main()
