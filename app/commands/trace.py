"""`lemsoccer trace`: a Table 1 style trace of one attempt (paper 6.2)."""
from __future__ import annotations

import json


def register(sub) -> None:
    p = sub.add_parser("trace", help="run a policy on one field and print a Table 1 style trace")
    p.add_argument("--seed", type=int, default=0, help="seed of the start and of the random policy")
    p.add_argument("--policy", default="random",
                   help="random (default), or a controller name (fuzzy, servo1, servo2) or a qtable.npz path")
    p.add_argument("--mapper", default="geometric", choices=["geometric", "vision"])
    p.add_argument("--noise", default="none", choices=["none", "paper", "paper+delay"],
                   help="sensor noise of Section 7b: none, paper (missed and phantom edges, transmitter), "
                        "paper+delay (and the 2-frame delay)")
    p.add_argument("--delay-frames", type=int, default=0, help="sensor delay in frames (paper 7b: 2)")
    p.add_argument("--max-actions", type=int, default=60, help="stop after this many actions")
    p.add_argument("--save-frames", metavar="DIR", help="write the camera image of every time step as PNG")
    p.add_argument("--json", action="store_true", help="one JSON object per time step")
    p.set_defaults(func=run)


def run(args) -> int:
    from core.experiments.table1 import trace_attempt

    rows = trace_attempt(seed=args.seed, policy=args.policy, mapper=args.mapper, noise=args.noise,
                         delay_frames=args.delay_frames, max_actions=args.max_actions,
                         save_frames=args.save_frames)
    if args.json:
        for r in rows:
            print(json.dumps(r))
        return 0
    print(f"{'time':>4} {'state':>5}  {'ball':<8} {'goal':<12} {'L':>1} {'R':>1}  {'errors':>6}")
    for r in rows:
        step = "" if r["state_step"] is None else str(r["state_step"])
        err = "" if not r["errors"] else str(r["errors"])
        print(f"{r['time_step']:>4} {step:>5}  {r['ball']:<8} {r['goal']:<12} {r['left']:>1} {r['right']:>1}  {err:>6}")
    last = rows[-1] if rows else {}
    print(f"outcome: {last.get('outcome')}")
    if rows:
        n = len(rows)
        correct = sum(r["errors"] == 0 for r in rows)
        print(f"time steps mapped completely correctly: {correct}/{n} ({100.0 * correct / n:.0f}%; "
              f"the paper saw about 60% in a shooting run, 6.2)")
    return 0
