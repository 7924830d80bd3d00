"""`lemsoccer train`: the headless main job (paper 6.1), LEM on goal size by default.

With ``--checkpoint-every N`` (default 5,000,000 steps) the run leaves checkpoints in
OUT/checkpoints/ (core/learning/trainer_state.py, core/files/checkpoints.py); ``--resume OUT``
continues from the newest whole one and ends with the same Q-table as an
uninterrupted run. Each checkpoint rebuilds the pymunk world (about 0.3 s for 2048
fields), so the interval should span many seconds of training: on 2 cores with 2048
fields, 5,000,000 steps cost about 5% of the wall time, 1,000,000 about 20%.

A run is never overwritten: an ``--out`` that already holds one (qtable.npz, qtable.csv,
metrics.csv, config.json or checkpoints) is refused with nothing changed, unless
``--resume`` continues that run or ``--overwrite`` first moves its files aside, into
OUT.previous-<UTC time>.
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
                                               " checkpoints/ (default: the --resume DIR, else runs/train); a"
                                               " folder that holds a run is refused, unless --overwrite or"
                                               " --resume it")
    p.add_argument("--overwrite", action="store_true",
                   help="train into an --out that holds a run: its files are first moved aside, into"
                        " OUT.previous-<UTC time> (nothing is deleted)")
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


RUN_FILES = ("qtable.npz", "qtable.csv", "metrics.csv", "config.json", "checkpoints")
"what a run leaves in its --out folder (checkpoints/ counts when it holds a checkpoint)."


def run_held(out: str) -> list[str]:
    """The files of a run in ``out`` (names as in RUN_FILES, checkpoints/ with a slash); [] for none."""
    from core.files.checkpoints import list_checkpoints

    held = []
    for name in RUN_FILES:
        path = os.path.join(out, name)
        if name == "checkpoints":
            if os.path.isdir(path) and list_checkpoints(path):
                held.append(name + "/")
        elif os.path.lexists(path):
            held.append(name)
    return held


def same_run(out: str, resume: str | None) -> bool:
    """Does ``--out`` name the run that ``--resume`` continues (its folder, or the folder of its checkpoints/)?"""
    if not resume:
        return False
    out, resume = os.path.abspath(out), os.path.abspath(resume)
    return out == resume or os.path.join(out, "checkpoints") == resume


def guard_out(out: str, args) -> list[str]:
    """Refuse (ValueError, nothing changed) an --out that holds another run, unless --overwrite;
    returns what is to be moved aside (empty if nothing)."""
    resuming = same_run(out, args.resume)
    if args.overwrite and resuming:
        raise ValueError(f"--overwrite would move aside the run in {out} that --resume continues;"
                         " give another --out for a new run")
    held = [] if resuming else run_held(out)
    if held and not args.overwrite:
        resume = f", --resume {out} continues it" if "checkpoints/" in held else ""
        raise ValueError(f"{out} already holds a run ({', '.join(held)}); nothing was changed: --overwrite moves"
                         f" it aside to {aside_name(out, '<UTC time>')} first{resume}, or give another --out")
    return held


def aside_name(out: str, stamp: str) -> str:
    """OUT.previous-STAMP, beside OUT (absolute when OUT is . or ..)."""
    norm = os.path.normpath(out)
    if os.path.basename(norm) in ("", ".", ".."):
        norm = os.path.abspath(norm)
    return f"{norm}.previous-{stamp}"


def move_aside(out: str, held: list[str]) -> str:
    """Move the run files ``held`` from ``out`` into a new sibling folder OUT.previous-<UTC time>."""
    base = aside_name(out, time.strftime("%Y%m%dT%H%M%SZ", time.gmtime()))
    aside, n = base, 1
    while os.path.lexists(aside):
        n += 1
        aside = f"{base}-{n}"
    moved = []
    try:
        os.makedirs(aside)
        for name in held:
            os.replace(os.path.join(out, name.rstrip("/")), os.path.join(aside, name.rstrip("/")))
            moved.append(name)
    except OSError as exc:  # one line, no traceback; nothing is deleted either way
        raise ValueError(f"could not move the earlier run in {out} aside to {aside}: {exc.strerror or exc}"
                         f" (moved: {', '.join(moved) or 'nothing'}); nothing was trained") from None
    return aside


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

    out = args.out or args.resume or "runs/train"
    held = guard_out(out, args)  # before anything is built or written
    if args.resume:
        trainer, _ = resume_from_args(args)
    else:
        trainer = Trainer(config_from_args(args))
    if held:  # --overwrite: the earlier run is kept, beside this one
        aside = move_aside(out, held)
        print(f"lemsoccer train: moved the earlier run in {out} ({', '.join(held)}) aside to {aside}",
              file=sys.stderr)
    config = trainer.config
    writer = None
    if config.checkpoint_every:
        writer = CheckpointWriter(os.path.join(out, "checkpoints"))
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
