"""`lemsoccer evaluate`: one controller on the fixed, seeded evaluation set (core/experiments/evaluate.py)."""
from __future__ import annotations

import json


def register(sub) -> None:
    from core.experiments.controllers import CONTROLLERS
    from core.experiments.evaluate import START_KINDS
    from core.learning.runner import ACTION_MODES
    from core.sim.robot import ROBOTS

    p = sub.add_parser("evaluate", help="success rate and mean steps of a controller on seeded starts (Table 2)",
                       description=__doc__)
    p.add_argument("--controller", required=True, choices=CONTROLLERS)
    p.add_argument("--qtable", metavar="PATH",
                   help="Q-table for --controller learned: a run folder of lemsoccer train (its qtable.npz), or an"
                        " .npz, .csv or .json table (as the dashboard downloads them)")
    p.add_argument("--episodes", type=int, default=1000, help="attempts (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the start set (and of random choices)")
    p.add_argument("--starts", default="paper", choices=START_KINDS,
                   help="paper (default): seen starts within 30 deg of behind the ball, where the servo scores "
                        "the paper's 72.3%%; seen: uniform with ball and goal in view; lem: the training "
                        "sampler; anywhere")
    p.add_argument("--mapper", default="geometric", choices=["geometric", "vision"])
    p.add_argument("--noise", default="none", choices=["none", "paper"])
    p.add_argument("--delay-frames", type=int, default=0, help="sensor delay in 33 ms frames (paper 7b: 2)")
    p.add_argument("--robot", default="ideal", choices=ROBOTS,
                   help="the real robot's effects (paper 6.2, 7): ideal, real (all of them) or one alone")
    p.add_argument("--actions", default="state-change", choices=ACTION_MODES,
                   help="what one action (state step) is: state-change (default, paper 4.2: the primitive repeats "
                        "until the state changes) or primitive (one 33 ms primitive, for a policy trained so)")
    p.add_argument("--max-primitives", type=int, default=None, help="step cap per attempt (default 1000 = 33 s)")
    p.add_argument("--servo-saturation", choices=["clip", "scale"], default=None,
                   help="servo: clip each wheel (default) or scale both wheels together (core/experiments/controllers.py)")
    p.add_argument("--servo-gain-time", type=float, default=None,
                   help="servo: time unit of k_theta and k_l in s (default 0.033: per video frame)")
    p.add_argument("--loops", type=int, default=0, metavar="N",
                   help="also show the N most common (state, action) sets of the timed-out attempts' last steps")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on the last line")
    p.set_defaults(func=run)


def run(args) -> int:
    from core.experiments.controllers import make_controller
    from core.experiments.evaluate import evaluate
    from core.files.qtable import load_qtable_any

    if args.controller == "learned" and not args.qtable:
        raise ValueError("--controller learned needs --qtable PATH (a run folder of lemsoccer train, or an .npz,"
                         " .csv or .json table)")
    q = load_qtable_any(args.qtable) if args.controller == "learned" else None  # a refusal: one line, exit 2
    servo = None
    if args.servo_saturation or args.servo_gain_time:
        from dataclasses import replace

        from core.experiments.controllers import ServoParams

        if args.controller not in ("servo1", "servo2"):
            raise ValueError("--servo-* options need --controller servo1 or servo2")
        if args.servo_gain_time is not None and args.servo_gain_time <= 0:
            raise ValueError("--servo-gain-time must be positive")
        servo = replace(ServoParams(), **{k: v for k, v in (("saturation", args.servo_saturation),
                                                            ("gain_time", args.servo_gain_time)) if v})
    controller = make_controller(args.controller, qtable=q, servo=servo)
    res = evaluate(controller, episodes=args.episodes, seed=args.seed, starts=args.starts, mapper=args.mapper,
                   noise=args.noise, delay_frames=args.delay_frames, max_primitives=args.max_primitives,
                   robot=args.robot, actions=args.actions)
    s = res.summary()
    if args.json:
        print(json.dumps(s))
        return 0
    lo, hi = s["ci95"]
    extra = f", servo {servo}" if servo else ""
    print(f"{s['controller']}{extra}: {s['episodes']} attempts (seed {s['seed']}, starts {s['starts']}, mapper {s['mapper']}, "
          f"noise {s['noise']}, delay {s['delay_frames']})")
    print(f"  success {100 * s['success_rate']:.1f}%  (95% CI {100 * lo:.1f}-{100 * hi:.1f}%)   "
          f"goals {s['goals']}  out {s['outs']}  timeout {s['timeouts']}")
    print(f"  mean steps to the goal: {s['mean_steps']:.1f} actions (state steps), "
          f"{s['mean_time_steps']:.1f} primitives of 33 ms")
    print(f"  {s['seconds']:.1f} s")
    if args.loops:
        _print_loops(res, args.loops, getattr(controller, "q", None))
    return 0


def _print_loops(res, top: int, q=None) -> None:
    import numpy as np

    from core.experiments.evaluate import TAIL, final_loops
    from core.spaces import states as S
    from core.spaces.actions import ACTION_LABELS

    f = final_loops(res, top)
    print(f"timeouts: {f['timeouts']}; with the ball lost during their last {TAIL} state steps: {f['ball_lost']}")
    for pairs, count in f["loops"]:
        parts = []
        for s, a in pairs:
            text = f"{S.label(s)} {ACTION_LABELS[a]}"
            if q is not None:
                best2 = np.sort(q[s])[-2:]
                text += f" (Q {best2[1]:.3f}, next {best2[0]:.3f})"
            parts.append(text)
        print(f"  {count:>4}  " + "  |  ".join(parts))
