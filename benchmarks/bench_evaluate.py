"""Wall time of the evaluation protocol: 1,000 attempts of each controller (issue: under 10 s).

Prints one line per controller: ``bench_evaluate controller=NAME episodes=N seconds=S``
(and the success rate, so a run that went wrong is visible). All attempts run as N
fields of one World, geometric mapper. ``learned`` uses --qtable if given, else a
seeded random Q-table: the policy is then poor and most attempts run to the
1000-primitive cap, the slowest case.
"""
from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    from core.experiments.controllers import CONTROLLERS, make_controller
    from core.experiments.evaluate import evaluate
    from core.spaces import states as S
    from core.spaces.actions import N_ACTIONS

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--qtable", help="Q-table for the learned controller")
    ap.add_argument("--mapper", default="geometric", choices=["geometric", "vision"])
    args = ap.parse_args()
    q = args.qtable or np.random.default_rng(0).random((S.N_STATES, N_ACTIONS))
    for name in CONTROLLERS:
        c = make_controller(name, qtable=q if name == "learned" else None)
        t0 = time.perf_counter()
        s = evaluate(c, episodes=args.episodes, seed=0, mapper=args.mapper).summary()
        dt = time.perf_counter() - t0
        print(f"bench_evaluate controller={name} episodes={args.episodes} seconds={dt:.2f} "
              f"mapper={args.mapper} success={s['success_rate']:.3f}", flush=True)


if __name__ == "__main__":
    main()
