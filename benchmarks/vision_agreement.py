"""How well the vision mapper agrees with the geometric one, and how wrong the paper's noise is.

Prints, one line each (a script can read them):

``vision_agreement sampler=S n=N agreement=A ball_pos=... goal_orient=... ball_seen=... goal_seen=...``
    noise off: the share of N random poses whose vision state equals the geometric
    state (``core.perception.agreement.agreement``), overall and per sub-state, for the samplers
    ``anywhere`` (``core.sim.starts.sample_anywhere``) and ``focused``
    (``core.sim.starts.sample_focused``), with the shares of poses that see ball and goal;
``vision_boundary sampler=S disagreements=K at_boundary=K ...``
    how many of the disagreeing poses a turn of at most 0.5 degree or a move of at most
    3 cm flips in the geometric mapper too (``core.perception.agreement.boundary_check``);
``noise_rates mapper=M noise=paper frames=F correct=C completely_wrong=W ...``
    the paper preset along random-policy rollouts (``core.experiments.table1.mapping_rates``):
    shares of frames mapped completely correctly / completely wrongly, over all frames
    and over those whose true state sees both ball and goal (Table 1's situation);
    the paper (6.2): about 0.60 and 0.15.

    python benchmarks/vision_agreement.py                 # 20000 poses a sampler
    python benchmarks/vision_agreement.py --poses 50000 --seed 1
"""
from __future__ import annotations

import argparse


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--poses", type=int, default=20000, help="random poses a sampler (default 20000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--fields", type=int, default=64, help="fields of the noise rollouts (default 64)")
    p.add_argument("--primitives", type=int, default=1500, help="frames of the noise rollouts (default 1500)")
    args = p.parse_args()

    from core.experiments.table1 import mapping_rates
    from core.perception.agreement import (
        BOUNDARY_MOVES_M,
        BOUNDARY_ROTATIONS_DEG,
        agreement,
        boundary_check,
    )

    for sampler in ("anywhere", "focused"):
        r = agreement(args.poses, seed=args.seed, sampler=sampler)
        subs = " ".join(f"{k}={r[k]:.4f}" for k in ("ball_pos", "ball_size", "goal_pos", "goal_size", "goal_orient"))
        print(f"vision_agreement sampler={sampler} n={r['n']} agreement={r['agreement']:.4f} {subs} "
              f"ball_seen={r['ball_seen']:.3f} goal_seen={r['goal_seen']:.3f}")
        b = boundary_check(args.poses, seed=args.seed, sampler=sampler)
        print(f"vision_boundary sampler={sampler} n={args.poses} disagreements={b['disagreements']} "
              f"at_boundary={b['at_boundary']} by_turn={b['turns']} by_move={b['moves']} "
              f"to_vision_state={b['to_vision_state']} max_turn_deg={max(BOUNDARY_ROTATIONS_DEG)} "
              f"max_move_m={max(BOUNDARY_MOVES_M)}")
    for mapper in ("geometric", "vision"):
        r = mapping_rates("paper", mapper, n_fields=args.fields, n_primitives=args.primitives, seed=args.seed)
        print(f"noise_rates mapper={mapper} noise=paper frames={r['frames']} correct={r['correct']:.3f} "
              f"completely_wrong={r['completely_wrong']:.3f} errors_per_frame={r['errors_per_frame']:.2f} "
              f"both_seen={r['both_seen']:.3f} correct_both_seen={r['correct_both_seen']:.3f} "
              f"completely_wrong_both_seen={r['completely_wrong_both_seen']:.3f} paper_correct=0.60 paper_wrong=0.15")


if __name__ == "__main__":
    main()
