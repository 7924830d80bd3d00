"""`lemsoccer experiment NAME`: the paper's experiments, each writing CSV and PNG into --out.

Experiments are looked up in ``EXPERIMENTS`` (name -> function(args) -> exit code);
adding one is one line there. Options an experiment does not use are ignored.
"""
from __future__ import annotations

import argparse
import json
import os
import sys


def _progress(label: str):
    import time

    t0 = time.perf_counter()
    last = [0.0]

    def show(trainer) -> None:
        now = time.perf_counter()
        if now - last[0] < 2.0 and trainer.primitives < trainer.config.steps:
            return
        last[0] = now
        sys.stderr.write(f"\r  training {label}: {trainer.primitives:>12,} / {trainer.config.steps:,} steps, "
                         f"stage {trainer.curriculum.stage}, {now - t0:.0f} s ")
        if trainer.primitives >= trainer.config.steps:
            sys.stderr.write("\n")
        sys.stderr.flush()

    return show


def _load_q(path):
    """The table of ``--qtable PATH``: a run folder (its qtable.npz), an .npz, .csv or .json file;
    the one loader of core/files/qtable.py, whose refusals are one-line ValueErrors naming the file."""
    if not path:
        return None
    from core.files.qtable import load_qtable_any

    return load_qtable_any(path)


def _finish(args, title: str, text: str, result: dict) -> int:
    print(title)
    print(text)
    for f in result["files"]:
        print(f"wrote {f}")
    if args.json:
        print(json.dumps({"rows": result["rows"]}, default=float))
    return 0


def _episodes(args, default: int) -> int:
    return default if args.episodes is None else args.episodes


def run_table2(args) -> int:
    from core.experiments.rows import table_text
    from core.experiments.table2 import by_angle_text, table2

    res = table2(_load_q(args.qtable), _episodes(args, 1000), args.seed, args.starts, args.steps, args.out,
                 None if args.quiet else _progress("learned policy"), workers=args.workers, robot=args.robot)
    text = table_text(res["rows"], ["label"], [("paper_success", "paper success"), ("paper_steps", "paper steps"),
                                               ("success_seen", "success, seen starts")])
    text += ("\n\nsuccess on the uniform seen starts by their approach angle (robot-ball line vs ball-goal line; "
             "0 = robot behind the ball; 'paper' starts are those within 30 deg):\n")
    text += by_angle_text(res["by_angle"])
    return _finish(args, f"Table 2 (paper 7a), starts '{args.starts}', seed {args.seed}; "
                         "steps = actions (state steps), time steps = 33 ms primitives", text, res)


def run_delay(args) -> int:
    from core.experiments.robustness import delay
    from core.experiments.rows import table_text

    res = delay(_load_q(args.qtable), _load_q(args.qtable_delayed), _episodes(args, 1000), args.seed, args.starts,
                args.delay_frames, args.steps, args.out, None if args.quiet else _progress("policy"),
                workers=args.workers)
    text = table_text(res["rows"], ["trained_delay", "eval_delay"],
                      [("paper_success_a", "paper (A)"), ("paper_success_b", "paper (B)")])
    return _finish(args, "Sensor delay (paper 7b-2), frames of 33 ms. Paper: 75% 'by the policy without delay', "
                         "60% 'by the policy with delay'; (A) both policies on a delayed robot, "
                         "(B) one policy run without and with delay", text, res)


def run_sim2real(args) -> int:
    from core.experiments.robustness import sim2real
    from core.experiments.rows import table_text

    res = sim2real(_load_q(args.qtable), _episodes(args, 500), args.seed, args.starts, args.steps, args.out,
                   None if args.quiet else _progress("policy (geometric mapper)"), workers=args.workers)
    text = table_text(res["rows"], ["controller", "condition"], [("paper_success", "paper")])
    return _finish(args, "Simulation to real (paper 6.2, 7): the real robot scored about 60%, about 20 points "
                         "below simulation; each real-robot effect alone, then all of them", text, res)


def run_gamma(args) -> int:
    from core.experiments.discount import gamma
    from core.experiments.rows import table_text

    gammas = tuple(float(g) for g in args.gammas.split(",") if g.strip())
    if not gammas or not all(0.0 < g < 1.0 for g in gammas):
        raise ValueError(f"--gammas must be comma-separated values in (0, 1), got {args.gammas!r}")
    res = gamma(gammas, _episodes(args, 1000), args.seed, args.starts, args.steps, args.out,
                None if args.quiet else _progress("policy"), workers=args.workers)
    text = table_text(res["rows"], ["gamma"], [("last_lem_shift", "last LEM shift (step)"),
                                               ("shown_primitives", "shown start: time steps")])
    return _finish(args, "Discount factor (paper Fig 7 b/c): a small discount (gamma near 1) 'takes many steps "
                         "to ensure the success', a large one (small gamma) 'tries to shoot immediately'; "
                         f"trajectories from start #{res['shown_start']}", text, res)


def run_table1(args) -> int:
    from core.experiments.shots import counts_text, table1

    if not args.qtable:
        raise ValueError("table1 needs --qtable PATH (a learned policy: a run folder of lemsoccer train, or an .npz,"
                         " .csv or .json table)")
    res = table1(_load_q(args.qtable), _episodes(args, 1000), args.seed, args.mapper, args.noise, out=args.out,
                 robot=args.robot)
    print(f"Table 1 (paper 6.2): states mapped along the successful shots of the greedy policy, mapper "
          f"'{args.mapper}', noise '{args.noise}', 'paper' starts, seed {args.seed}: {res['attempts']} of "
          f"{res['episodes']} attempts scored, {res['frames']} time steps (33 ms), {res['state_steps']} state steps")
    print(counts_text(res))
    if res["frames"]:
        print(f"errors per time step: {res['errors_per_frame']:.2f}; true state sees ball and goal in "
              f"{100 * res['both_seen']:.0f}% of the time steps (the paper's shot: 29 of 30)")
        print()
        print(res["shot"]["text"])
    else:
        print("no successful attempt: nothing counted")
    for f in res["files"]:
        print(f"wrote {f}")
    if args.json:
        print(json.dumps({"per_frame": res["shares"]["per_frame"], "per_state_step": res["shares"]["per_state_step"],
                          "frames": res["frames"], "attempts": res["attempts"]}))
    return 0


def _runs_progress(args, what: str):
    """progress(name, trainer) for experiments that train several named runs: a line on stderr
    every million steps of each run (nothing with --quiet)."""
    last = {}

    def progress(name, trainer):
        if not args.quiet and trainer.primitives - last.get(name, 0) >= 1_000_000:
            last[name] = trainer.primitives
            sys.stderr.write(f"\r  {what} {name}: {trainer.primitives:>12,} / {trainer.config.steps:,} steps, "
                             f"stage {trainer.curriculum.stage}  ")
            sys.stderr.flush()

    return progress


def _run_figure(args, figure: str) -> int:
    from core.experiments import figures as L

    steps = 12_000_000 if args.steps is None else args.steps
    res = L.run_figure(figure, steps=steps, seed=args.seed, workers=args.workers, out=args.out,
                       progress=_runs_progress(args, figure))
    if not args.quiet:
        sys.stderr.write("\n")
    print(L.table(figure, res))
    print(f"wrote {os.path.join(args.out, figure + '.csv')}")
    print(f"wrote {os.path.join(args.out, figure + '.png')}")
    if args.json:
        print(json.dumps({name: r["summary"] for name, r in res.items()}, default=float))
    return 0


def run_fig8(args) -> int:
    return _run_figure(args, "fig8")


def run_fig9(args) -> int:
    return _run_figure(args, "fig9")


def run_deviation(args) -> int:
    from core.experiments.deviation import (
        comparison_text,
        deviation,
        rows_text,
        seed_rows_text,
    )
    from core.experiments.sweep.tasks import parse_seeds

    seeds = [args.seed] if args.seeds is None else parse_seeds(args.seeds)
    res = deviation(_episodes(args, 1000), starts=args.starts, steps=args.steps, out=args.out,
                    progress=_runs_progress(args, "deviation"), workers=args.workers, seeds=seeds)
    if not args.quiet:
        sys.stderr.write("\n")
    over = (f"{len(seeds)} seeds ({args.seeds}), each its own training and its own starts; success: mean over "
            "seeds, 95% CI over seeds" if len(seeds) > 1 else f"seed {seeds[0]}; 95% CI over attempts (Wilson)")
    print(f"State-action deviation (paper 4.2, Fig 3), starts '{args.starts}', {over}: k = {res['k']:.3f} "
          f"primitives per state-change action (training), gamma_p = 0.8^(1/k) = {res['gamma_p']:.4f}; "
          f"{res['steps']:,} steps per policy; actions and time steps (33 ms) to the goal over every successful "
          "attempt; s'==s: share of actions leaving the state unchanged, over training's updates and over the "
          "evaluation's actions")
    print(rows_text(res["rows"]))
    if len(seeds) > 1:
        print()
        print(seed_rows_text(res["seed_rows"]))
    print()
    print(comparison_text(res))
    for f in res["files"]:
        print(f"wrote {f}")
    if args.json:
        print(json.dumps(res["summaries"], default=float))
    return 0


EXPERIMENTS = {
    "fig8": run_fig8,
    "fig9": run_fig9,
    "table1": run_table1,
    "table2": run_table2,
    "delay": run_delay,
    "sim2real": run_sim2real,
    "gamma": run_gamma,
    "deviation": run_deviation,
}


def register(sub) -> None:
    from core.experiments.evaluate import START_KINDS
    from core.perception.factory import MAPPERS
    from core.perception.noise import NOISE_PRESETS
    from core.sim.robot import ROBOTS

    p = sub.add_parser("experiment", help="run one of the paper's experiments (CSV + PNG into --out)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("name", choices=sorted(EXPERIMENTS), help="which experiment")
    p.add_argument("--out", default=None, help="folder for the CSV and PNG (default runs/experiments; "
                                                "table1 writes table1.csv and table1_shot.txt only when given)")
    p.add_argument("--episodes", type=int, default=None,
                   help="evaluation attempts per condition (default 1000; sim2real 500)")
    p.add_argument("--seed", type=int, default=0, help="seed of the evaluation starts and of training")
    p.add_argument("--seeds", default=None, metavar="SEEDS",
                   help="deviation: several seeds, e.g. 0..4, 0,3,7 or 0..4,10 (each trains its own policies and "
                        "is judged on its own starts; success is the mean over seeds with its 95%% CI); "
                        "default: --seed alone")
    p.add_argument("--starts", default="paper", choices=START_KINDS, help="evaluation start set (core/experiments/evaluate.py): paper (default: seen, within 30 deg of "
                        "behind the ball), seen, lem or anywhere")
    p.add_argument("--qtable", metavar="PATH",
                   help="use this Q-table (trained without delay) instead of training one: a run folder of "
                        "lemsoccer train (its qtable.npz), or an .npz, .csv or .json table (table1: required, the "
                        "policy whose shots are counted)")
    p.add_argument("--qtable-delayed", metavar="PATH",
                   help="delay: Q-table trained with the delay (folder, .npz, .csv or .json), instead of training one")
    p.add_argument("--steps", type=int, default=None,
                   help="training budget per policy in primitive steps (default: TrainConfig's 12,000,000)")
    p.add_argument("--workers", type=int, default=2, help="training processes (default 2, as lemsoccer train)")
    p.add_argument("--mapper", default="geometric", choices=MAPPERS, help="table1: the robot's state mapper")
    p.add_argument("--noise", default="none", choices=sorted(NOISE_PRESETS),
                   help="table1: sensor noise of paper 7b (none, paper, paper+delay)")
    p.add_argument("--delay-frames", type=int, default=2, help="delay: frames of delay (paper 7b: 2)")
    p.add_argument("--robot", default="ideal", choices=ROBOTS,
                   help="table2, table1: evaluate on this robot (paper 6.2, 7: ideal, real or one effect alone); "
                        "sim2real evaluates on all of them")
    p.add_argument("--gammas", default="0.6,0.8,0.95", help="gamma: comma-separated discount factors")
    p.add_argument("--json", action="store_true", help='last stdout line: JSON {"rows": [...]} (table1: '
                                                        '{"per_frame": ..., "per_state_step": ..., "frames", "attempts"}; '
                                                        'deviation: {"state-change": {"success_rate", "ci95", '
                                                        '"mean_steps"}, "primitive": {...}, ...})')
    p.add_argument("--quiet", action="store_true", help="no training progress on stderr")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.episodes is not None and args.episodes < 1:
        raise ValueError("--episodes must be at least 1")
    if args.out is None and args.name != "table1":
        args.out = "runs/experiments"
    for path in (args.qtable, args.qtable_delayed):
        _load_q(path)  # a bad table is refused (one line, exit 2) before --out is made
    if args.out:
        os.makedirs(args.out, exist_ok=True)
    return EXPERIMENTS[args.name](args)
