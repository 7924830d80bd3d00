"""Speed of the whole training loop (geometric mapper, LEM on goal size).

Prints machine-readable lines:

    bench_train workers=W fields=N steps=S wall_s=T steps_per_s=X last_stage_at_s=L

``steps_per_s`` counts 33 ms primitive steps summed over fields, including start-up of
the worker processes; ``last_stage_at_s`` is the wall time from the start until the
curriculum reached its last stage (S3). The default run is the default
``lemsoccer train`` (12M steps, 2048 fields, 2 workers).
"""
from __future__ import annotations

import argparse
import time


def measure(workers: int, fields: int, steps: int, seed: int = 0) -> dict:
    from core.learning.config import TrainConfig
    from core.learning.training import Trainer

    t0 = time.perf_counter()
    reached = {}

    def progress(tr):
        if tr.curriculum.stage == tr.curriculum.m and "t" not in reached:
            reached["t"] = time.perf_counter() - t0

    trainer = Trainer(TrainConfig(steps=steps, fields=fields, workers=workers, seed=seed))
    trainer.run(progress=progress, progress_every=0.0)
    wall = time.perf_counter() - t0
    return {"workers": workers, "fields": fields, "steps": trainer.primitives, "wall_s": wall,
            "steps_per_s": trainer.primitives / wall, "last_stage_at_s": reached.get("t", float("nan"))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=12_000_000)
    ap.add_argument("--fields", type=int, default=2048)
    ap.add_argument("--workers", default="1,2")
    args = ap.parse_args()
    for w in (int(x) for x in args.workers.split(",")):
        r = measure(w, args.fields, args.steps)
        print("bench_train " + " ".join(f"{k}={v:.1f}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items()),
              flush=True)


if __name__ == "__main__":
    main()
