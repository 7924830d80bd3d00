"""`lemsoccer train`: the headless main job (paper 6.1), LEM on goal size by default."""
from __future__ import annotations

import csv
import json
import os
import sys
import time


def register(sub) -> None:
    from core.training import TrainConfig

    d = TrainConfig()
    p = sub.add_parser("train", help="train a Q-table (LEM on goal size by default)")
    p.add_argument("--curriculum", default=d.curriculum, choices=["lem-goal-size", "lem-ball-position", "none"])
    p.add_argument("--steps", type=int, default=d.steps, help=f"primitive steps of 33 ms in all (default {d.steps:,})")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--fields", type=int, default=d.fields, help="fields simulated side by side")
    p.add_argument("--mapper", default=d.mapper, choices=["geometric", "vision"])
    p.add_argument("--noise", default=d.noise, choices=["none", "paper"])
    p.add_argument("--delay-frames", type=int, default=d.delay_frames)
    p.add_argument("--alpha", type=float, default=d.alpha)
    p.add_argument("--gamma", type=float, default=d.gamma)
    p.add_argument("--dt", type=int, default=d.dt, help="LEM check interval in state-change steps")
    p.add_argument("--stop-after", type=int, default=None, help="partial knowledge: stay in S_j after stage j")
    p.add_argument("--explore-epsilon", type=float, default=d.explore_epsilon,
                   help="probability of a random action (1.0: random behaviour, the paper's LEM)")
    p.add_argument("--workers", type=int, default=2,
                   help="processes simulating fields (default 2, one per core here; same seed and workers, same Q-table)")
    p.add_argument("--out", default="runs/train", help="folder for qtable.npz, qtable.csv, metrics.csv, config.json")
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def config_from_args(args):
    from core.training import TrainConfig

    return TrainConfig(curriculum=args.curriculum, steps=args.steps, seed=args.seed, fields=args.fields,
                       mapper=args.mapper, noise=args.noise, delay_frames=args.delay_frames, alpha=args.alpha,
                       gamma=args.gamma, dt=args.dt, stop_after=args.stop_after,
                       explore_epsilon=args.explore_epsilon, workers=args.workers).validate()


def progress_bar(total: int, stream=sys.stderr):
    t0 = time.perf_counter()

    def show(trainer) -> None:
        done = trainer.primitives
        frac = min(1.0, done / total) if total else 1.0
        el = time.perf_counter() - t0
        rate = done / el if el > 0 else 0.0
        last = trainer.curriculum.last
        bar = "#" * int(30 * frac)
        stream.write(f"\r[{bar:<30}] {100 * frac:5.1f}% {done:>11,} steps {rate / 1e3:7.0f}k/s "
                     f"stage {trainer.curriculum.stage}/{max(trainer.curriculum.m, 1)} "
                     f"dQ {last.get('delta_q', float('nan')):.3g} eps {last.get('epsilon', float('nan')):.3g}  ")
        if done >= total:
            stream.write("\n")
        stream.flush()

    return show


def write_outputs(trainer, out: str) -> None:
    from core import states as S
    from core.qlearning import atomic_write, qtable_csv, save_qtable

    os.makedirs(out, exist_ok=True)
    summary = trainer.summary()
    save_qtable(os.path.join(out, "qtable.npz"), trainer.q, meta={"config": trainer.config.to_dict(), **summary})
    atomic_write(os.path.join(out, "qtable.csv"), qtable_csv(trainer.q).encode())
    write_metrics_csv(os.path.join(out, "metrics.csv"), trainer.metrics)
    atomic_write(os.path.join(out, "config.json"),
                 json.dumps({"config": trainer.config.to_dict(), "summary": summary}, indent=2).encode())


METRIC_COLUMNS = ["step", "updates", "stage", "sum_max_q", "sum_max_q_stage", "delta_q", "delta_q_all", "epsilon",
                  "shifted", "attempts", "success_recent"]


def write_metrics_csv(path: str, metrics: list[dict]) -> None:
    import io

    from core.qlearning import atomic_write

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=METRIC_COLUMNS, extrasaction="ignore")
    w.writeheader()
    for m in metrics:
        w.writerow(m)
    atomic_write(path, buf.getvalue().encode())


def run(args) -> int:
    from core.training import Trainer

    config = config_from_args(args)
    trainer = Trainer(config)
    progress = None if args.quiet else progress_bar(config.steps)
    summary = trainer.run(progress=progress)
    write_outputs(trainer, args.out)
    if not args.json:
        print(f"trained {summary['steps']:,} steps in {summary['wall_s']:.1f} s "
              f"({summary['steps_per_s']:,.0f} steps/s); stage {summary['stage']}/{summary['stages']}, "
              f"shifts at {[s['step'] for s in summary['shifts']]}; wrote {args.out}/qtable.npz")
    else:
        print(json.dumps(summary))
    return 0
