"""`lemsoccer train`: the headless main job (paper 6.1), LEM on goal size by default.

With ``--checkpoint-every N`` (default 5,000,000 steps) the run leaves checkpoints in
OUT/checkpoints/ (core/learning/trainer_state.py, core/files/checkpoints.py); ``--resume OUT``
continues from the newest whole one and ends with the same Q-table as an
uninterrupted run. Each checkpoint rebuilds the pymunk world (about 0.3 s for 2048
fields), so the interval should span many seconds of training: on 2 cores with 2048
fields, 5,000,000 steps cost about 5% of the wall time, 1,000,000 about 20%.
"""
from __future__ import annotations

import csv
import json
import os
import sys
import time

from core.learning.config import TrainConfig, config_fields

from ..train_fields import add_config_flags


def register(sub) -> None:
    p = sub.add_parser("train", help="train a Q-table (LEM on goal size by default)")
    add_config_flags(p)  # one per TrainConfig field: --curriculum, --steps, --delay-frames ...
    p.add_argument("--resume", metavar="DIR", default=None,
                   help="continue the run in DIR (its --out folder, or its checkpoints/ folder) from the newest whole"
                        " checkpoint; settings come from the checkpoint (a flag that differs is refused, except"
                        " --steps, a new budget)")
    p.add_argument("--out", default=None, help="folder for qtable.npz, qtable.csv, metrics.csv, config.json and"
                                               " checkpoints/ (default: the --resume DIR, else runs/train)")
    p.add_argument("--progress-every", type=float, default=0.5, help="seconds between progress updates")
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run, flag_defaults={k: p.get_default(k) for k in CONFIG_FLAGS})


# the TrainConfig fields, each set by the flag of the same name (app/train_fields.py)
CONFIG_FLAGS = tuple(name for name, *_ in config_fields())


def config_from_args(args):
    return TrainConfig(**{k: getattr(args, k) for k in CONFIG_FLAGS}).validate()


def resume_from_args(args):
    """(trainer, checkpoint folder) continuing ``args.resume``; refuses flags that differ from its config."""
    from core.files.checkpoints import find_checkpoint, set_aside
    from core.learning.training import Trainer

    folder = checkpoint_folder(args.resume)
    _, meta, _, _ = find_checkpoint(folder)  # raises with the reasons if none is usable
    saved = TrainConfig.from_state(meta).to_dict()
    given = {k: getattr(args, k) for k in CONFIG_FLAGS if getattr(args, k) != args.flag_defaults[k]}
    differ = [k for k, v in given.items() if k != "steps" and v != saved[k]]
    if differ:
        raise ValueError("--resume takes its settings from the checkpoint; these flags differ from it: " + ", ".join(
            f"--{k.replace('_', '-')} {given[k]} (checkpoint: {saved[k]})" for k in differ))
    trainer, path, refused = Trainer.resume(folder, steps=given.get("steps"))
    for bad, why in refused:
        print(f"lemsoccer train: skipped {bad}: {why}", file=sys.stderr)
    set_aside(refused)  # renamed to .refused, so that the next checkpoints do not sort behind them
    print(f"lemsoccer train: resuming from {path} at step {trainer.primitives:,}", file=sys.stderr)
    return trainer, folder


def checkpoint_folder(run_dir: str) -> str:
    """The checkpoints of a run: DIR/checkpoints/, or DIR itself if it holds ckpt-*.npz files."""
    from core.files.checkpoints import list_checkpoints

    sub = os.path.join(run_dir, "checkpoints")
    if not os.path.isdir(run_dir):
        raise FileNotFoundError(f"--resume: no folder {run_dir}")
    return run_dir if list_checkpoints(run_dir) and not os.path.isdir(sub) else sub


def clear_checkpoints(folder: str) -> None:
    """A new run in a folder: the checkpoints of an earlier run there go (they would mix with this one's)."""
    from core.files.checkpoints import list_checkpoints

    old = [p for _, p in list_checkpoints(folder)] if os.path.isdir(folder) else []
    for path in old:
        os.unlink(path)
    if old:
        print(f"lemsoccer train: removed {len(old)} checkpoint(s) of an earlier run from {folder}"
              " (--resume continues a run)", file=sys.stderr)


def progress_bar(total: int, stream=sys.stderr, start: int = 0):
    t0 = time.perf_counter()

    def show(trainer) -> None:
        done = trainer.primitives
        frac = min(1.0, done / total) if total else 1.0
        el = time.perf_counter() - t0
        rate = (done - start) / el if el > 0 else 0.0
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
    from core.files.atomic import atomic_write
    from core.files.qtable import qtable_csv, save_qtable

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

    from core.files.atomic import atomic_write

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=METRIC_COLUMNS, extrasaction="ignore")
    w.writeheader()
    for m in metrics:
        w.writerow(m)
    atomic_write(path, buf.getvalue().encode())


def run(args) -> int:
    from core.files.checkpoints import CheckpointWriter
    from core.learning.training import Trainer

    resumed_from = None
    if args.resume:
        trainer, resumed_from = resume_from_args(args)
    else:
        trainer = Trainer(config_from_args(args))
    out = args.out or args.resume or "runs/train"
    config = trainer.config
    writer = None
    if config.checkpoint_every:
        folder = os.path.join(out, "checkpoints")
        if resumed_from is None or os.path.abspath(folder) != os.path.abspath(resumed_from):
            clear_checkpoints(folder)
        writer = CheckpointWriter(folder)
    progress = None if args.quiet else progress_bar(config.steps, start=trainer.primitives)
    summary = trainer.run(progress=progress, progress_every=args.progress_every, on_checkpoint=writer)
    write_outputs(trainer, out)
    if not args.json:
        print(f"trained {summary['steps']:,} steps in {summary['wall_s']:.1f} s "
              f"({summary['steps_per_s']:,.0f} steps/s); stage {summary['stage']}/{summary['stages']}, "
              f"shifts at {[s['step'] for s in summary['shifts']]}; wrote {out}/qtable.npz")
    else:
        print(json.dumps(summary))
    return 0
