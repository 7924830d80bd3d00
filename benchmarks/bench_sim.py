"""Primitive steps per second of the field with the geometric mapper (issue: the field).

Prints one line per configuration: ``bench_sim fields=N workers=W steps_per_s=X``.
Each step is one 33 ms primitive on one field: pymunk physics, outcomes, the
pinhole mapper and the repeat-until-the-state-changes bookkeeping (random actions).
``workers=2`` runs two independent processes (one per core) and sums their rates.
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import time

import numpy as np


def run(fields: int, seconds: float, seed: int = 0) -> float:
    from core.learning.runner import ActionRunner
    from core.perception.mapper import GeometricMapper
    from core.sim.starts import sample_anywhere
    from core.sim.world import World

    rng = np.random.default_rng(seed)
    world = World(fields)
    runner = ActionRunner(world, GeometricMapper(fields))
    idx = np.arange(fields)
    runner.place(idx, *sample_anywhere(rng, fields))
    runner.begin(idx, rng.integers(9, size=fields))
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(20):
            end = runner.step()
            steps += fields
            if len(end.idx):
                over = end.idx[end.attempt_over]
                if len(over):
                    runner.place(over, *sample_anywhere(rng, len(over)))
                runner.begin(end.idx, rng.integers(9, size=len(end.idx)))
    return steps / (time.perf_counter() - t0)


def _worker(args):
    return run(*args)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=3.0)
    args = ap.parse_args()
    for fields, workers in ((1, 1), (1024, 1), (1024, 2)):
        if workers == 1:
            rate = run(fields, args.seconds)
        else:
            with mp.get_context("spawn").Pool(workers) as pool:
                rate = sum(pool.map(_worker, [(fields, args.seconds, s) for s in range(workers)]))
        print(f"bench_sim fields={fields} workers={workers} steps_per_s={rate:.0f}", flush=True)


if __name__ == "__main__":
    main()
