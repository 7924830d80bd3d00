"""How much a second core gives on this machine, with no sweep code at all (issue: sweeps).

The same work in one process, then in two processes side by side, each timed in its own
process: the grid-world searches of one Fig 6 sweep task (``core.experiments.gridworld.search_time``,
n = 2..8, all three methods, six seeds) and a plain integer loop. If both processes took
as long as the one alone, two workers would give 2x; what they take instead is the ceiling
of any two-worker speedup for that work here.

    bench_cores work=gridworld processes=1 wall_s=[...] cpu_s=[...]
    bench_cores work=gridworld processes=2 wall_s=[...] cpu_s=[...] ceiling=X
    bench_cores work=loop ...
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import time


def gridworld(seed: int) -> tuple[float, float]:
    import numpy as np

    from core.experiments import gridworld as gw

    t, c = time.perf_counter(), time.process_time()
    for s in range(6):
        for n in range(2, 9):
            for m in gw.METHODS:
                gw.search_time(n, m, np.random.default_rng([seed, s, n]))
    return time.perf_counter() - t, time.process_time() - c


def loop(_: int) -> tuple[float, float]:
    t, c = time.perf_counter(), time.process_time()
    x = 0
    for i in range(60_000_000):
        x += i * i
    return time.perf_counter() - t, time.process_time() - c


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    ctx = mp.get_context("spawn")
    for _ in range(args.rounds):
        for name, fn in (("gridworld", gridworld), ("loop", loop)):
            alone = None
            for procs in (1, 2):
                with ctx.Pool(procs) as pool:
                    res = pool.map(fn, range(procs))
                walls = [round(w, 2) for w, _ in res]
                cpus = [round(c, 2) for _, c in res]
                line = f"bench_cores work={name} processes={procs} wall_s={walls} cpu_s={cpus}"
                if procs == 1:
                    alone = walls[0]
                else:
                    line += f" ceiling={2 * alone / max(walls):.2f}"
                print(line, flush=True)


if __name__ == "__main__":
    main()
