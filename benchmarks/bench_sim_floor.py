"""What one primitive on ONE field costs at the least, piece by piece (issue: the field).

The N=1 target of bench_sim is 200,000 primitive steps/s: 5.0 microseconds per step for
physics, pose I/O, the mapper and the action bookkeeping together. This prints the
cost of the pieces that no Python code of ours can avoid when one field goes through
the batched code (pymunk's own step of a one-field Space, one pymunk.batch set and get,
one numpy call on a length-1 array), and of our World.step and mapper for N=1:

    bench_sim_floor part=space_step us=X
    bench_sim_floor part=batch_set_get us=X
    bench_sim_floor part=numpy_call_1 us=X
    bench_sim_floor part=world_step us=X
    bench_sim_floor part=mapper_map us=X
    bench_sim_floor budget_us=5.0 floor_us=X   (space_step + batch_set_get)
"""
from __future__ import annotations

import argparse
import time

import numpy as np


def per_call_us(fn, n: int) -> float:
    fn()
    best = float("inf")
    for _ in range(3):  # best of three: the least disturbed by other work on the machine
        t = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t) / n * 1e6)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--calls", type=int, default=20000)
    args = ap.parse_args()
    import pymunk.batch as pb

    from core.perception.mapper import GeometricMapper
    from core.sim.world import _GET_FLAGS, _SET_FLAGS, World

    w = World(1)
    w.place(0, (0.0, 0.0), 1.0, (0.5, 0.5))
    m = GeometricMapper(1)
    m.reset(w, np.arange(1))

    def batch_io():
        pb.set_space_bodies(w.space, _SET_FLAGS, w._set_buf)
        w._get_buf.clear()
        pb.get_space_bodies(w.space, _GET_FLAGS, w._get_buf)

    x = np.zeros(1)
    one, n = np.ones(1), args.calls
    parts = {
        "space_step": per_call_us(lambda: w.space.step(0.033), n),
        "batch_set_get": per_call_us(batch_io, n),
        "numpy_call_1": per_call_us(lambda: np.multiply(x, x, out=x), n),
        "world_step": per_call_us(lambda: w.step(one, one), n // 4),
        "mapper_map": per_call_us(lambda: m.map(w), n // 4),
    }
    for name, us in parts.items():
        print(f"bench_sim_floor part={name} us={us:.2f}", flush=True)
    floor = parts["space_step"] + parts["batch_set_get"]
    print(f"bench_sim_floor budget_us=5.0 floor_us={floor:.2f} max_steps_per_s={1e6 / floor:.0f}", flush=True)


if __name__ == "__main__":
    main()
