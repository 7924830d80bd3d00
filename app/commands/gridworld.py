"""`lemsoccer gridworld`: the grid-world experiment of Section 5.3 / Figure 6.

Median search time (steps until the greedy policy is optimal everywhere) versus
depth k = 2(n-1) for Q-learning with LEM, without LEM from the bottom-left corner
("fixed") and without LEM from random starts ("random").
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys

from core.experiments import gridworld as gw

DEFAULT_SIZES = "2,3,4,5,6,7,8"
DEFAULT_SEEDS = 7
DEFAULT_MAX_STEPS = 2_000_000
_STYLE = {"lem": ("-", "o", "with LEM"),
          "fixed": ("--", "s", "without LEM, fixed start (bottom left)"),
          "random": (":", "^", "without LEM, random start")}


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "gridworld",
        help="Fig. 6: search time vs depth k on the n x n grid world (LEM vs plain Q-learning)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    which = p.add_mutually_exclusive_group()
    which.add_argument("--sizes", default=None,
                       help=f"comma-separated grid sizes n (default {DEFAULT_SIZES})")
    which.add_argument("--k", default=None,
                       help="comma-separated even depths k = 2(n-1), instead of --sizes")
    p.add_argument("--seeds", type=int, default=DEFAULT_SEEDS,
                   help=f"runs per (k, method); medians are reported (default {DEFAULT_SEEDS})")
    p.add_argument("--seed", type=int, default=0, help="base random seed (default 0)")
    p.add_argument("--max-steps", type=int, default=DEFAULT_MAX_STEPS,
                   help=f"step cap per run; capped runs count as censored (default {DEFAULT_MAX_STEPS})")
    p.add_argument("--after-last", choices=("all", "last"), default="all",
                   help="LEM starts after the last set S_k is done: all non-goal cells (default) or S_k")
    p.add_argument("--out", default=None, help="directory for fig6.csv and fig6.png")
    p.add_argument("--json", action="store_true",
                   help='last stdout line: JSON {"k", "lem", "fixed", "random", "fits"}')
    p.set_defaults(func=run)


def _int_list(text: str, what: str) -> list[int]:
    try:
        vals = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise ValueError(f"{what} must be comma-separated integers, got {text!r}") from None
    if not vals:
        raise ValueError(f"{what} is empty")
    return vals


def _sizes(args) -> list[int]:
    if args.k is not None:
        return [gw.size_for_depth(k) for k in _int_list(args.k, "--k")]
    ns = _int_list(args.sizes or DEFAULT_SIZES, "--sizes")
    if min(ns) < 2:
        raise ValueError(f"--sizes must all be >= 2, got {ns}")
    return ns


def _num(x: float):
    return int(x) if float(x).is_integer() else float(x)


def _fmt_fit(method: str, fit: dict) -> list[str]:
    lines = []
    lin, ex = fit["linear"], fit["exponential"]
    if lin:
        lines.append(f"{method:6s} linear      steps = {lin['slope']:.4g} k + {lin['intercept']:.4g}"
                     f"   R^2 = {lin['r2']:.3f}  ({lin['points']} pts)")
    if ex:
        lines.append(f"{method:6s} exponential steps = {ex['base']:.4g}^k * {math.exp(ex['log_intercept']):.4g}"
                     f"   (log slope {ex['log_slope']:.4g})   R^2 = {ex['r2']:.3f}")
    pw = fit.get("power")
    if pw:
        lines.append(f"{method:6s} power law   steps = {pw['coef']:.4g} k^{pw['exponent']:.3f}"
                     f"   R^2 = {pw['r2']:.3f}  (diagnostic, not in the paper)")
    if not lin and not ex:
        lines.append(f"{method:6s} (too few uncensored points to fit)")
    return lines


def _write_outputs(out_dir: str, ns: list[int], res: dict) -> None:
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, "fig6.csv"), "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["k", "n"] + list(gw.METHODS) + [f"{m}_censored_runs" for m in gw.METHODS])
        for i, (k, n) in enumerate(zip(res["k"], ns)):
            w.writerow([k, n] + [_num(res[m][i]) for m in gw.METHODS]
                       + [res["censored"][m][i] for m in gw.METHODS])
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    for m in gw.METHODS:
        ls, mk, label = _STYLE[m]
        ax.plot(res["k"], res[m], ls=ls, marker=mk, color="k", label=label)
        cens = [(k, y) for k, y, c in zip(res["k"], res[m], res["censored"][m]) if 2 * c >= res["seeds"]]
        if cens:
            ax.plot([c[0] for c in cens], [c[1] for c in cens], ls="none", marker="x",
                    color="r", ms=9, label=None)
    ax.set_yscale("log")
    ax.set_xlabel("maximum distance to the goal k = 2(n-1)")
    ax.set_ylabel("search time (steps, median)")
    ax.set_title(f"Grid world (Asada et al. 1996, Fig. 6), {res['seeds']} seeds")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    for m in gw.METHODS:  # the paper's 5.1 count: attempts (LEM: until its last shift)
        ls, mk, label = _STYLE[m]
        ys = res["lem_attempts"] if m == "lem" else res["attempts"][m]
        pts = [(k, y) for k, y in zip(res["k"], ys) if y is not None]
        ax2.plot([p[0] for p in pts], [p[1] for p in pts], ls=ls, marker=mk, color="k",
                 label=label + (" (until its last shift)" if m == "lem" else " (until all optimal)"))
    ax2.set_yscale("log")
    ax2.set_xlabel("maximum distance to the goal k = 2(n-1)")
    ax2.set_ylabel("attempts (median)")
    ax2.set_title("the same, counted in attempts (paper 5.1)")
    ax2.grid(True, which="both", alpha=0.3)
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "fig6.png"), dpi=120)
    plt.close(fig)


def run(args) -> int:
    ns = _sizes(args)
    if args.seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {args.seeds}")
    if args.max_steps < 1:
        raise ValueError(f"--max-steps must be >= 1, got {args.max_steps}")
    res = gw.run_fig6(ns, seeds=args.seeds, seed=args.seed, max_steps=args.max_steps,
                      after_last=args.after_last,
                      progress=lambda msg: print(msg, file=sys.stderr, flush=True))
    print(f"Grid world, alpha={gw.ALPHA}, gamma={gw.GAMMA}, p_move={gw.P_MOVE}; median search time "
          f"over {args.seeds} seeds (seed {args.seed}), cap {args.max_steps} steps")
    print(f"{'k':>3} {'n':>3} | {'lem':>10} | {'fixed':>10} | {'random':>10}")
    for i, (k, n) in enumerate(zip(res["k"], ns)):
        cells = []
        for m in gw.METHODS:
            c = res["censored"][m][i]
            cells.append(f"{res[m][i]:>10.0f}" + (f"*{c}" if c else "  "))
        print(f"{k:>3} {n:>3} | " + " | ".join(cells))
    ends = ", ".join(f"k={k}: {'-' if e is None else f'{e:.0f}'}"
                     for k, e in zip(res["k"], res["lem_schedule_end"]))
    print(f"LEM schedule end (step of the last shift S_k -> all, median over runs that got there): {ends}")
    if "lem" in res["attempts"]:
        per = ", ".join(f"k={k}: {a:.0f} ({s / max(a, 1.0):.1f} steps each)"
                        for k, a, s in zip(res["k"], res["attempts"]["lem"], res["lem"]))
        print(f"LEM attempts (median): {per}")
        lem_att = ", ".join(f"k={k}: {'-' if a is None else f'{a:.0f}'}" for k, a in zip(res["k"], res["lem_attempts"]))
        print(f"LEM attempts until its last shift (the paper's 5.1 count, median): {lem_att}")
        for m, f in res["fits_attempts"].items():
            if f["linear"] is not None:
                print(f"  attempts, {m:6s}: linear R^2 {f['linear']['r2']:.3f} (slope {f['linear']['slope']:.1f}/k), "
                      f"exponential {f['exponential']['base']:.3f}^k R^2 {f['exponential']['r2']:.3f}")
    if any(any(v) for v in res["censored"].values()):
        print("*c: c runs hit the step cap (counted at the cap; a censored median is a lower bound)")
    print("fits (uncensored medians only):")
    for m in gw.METHODS:
        for line in _fmt_fit(m, res["fits"][m]):
            print("  " + line)
    if args.out:
        _write_outputs(args.out, ns, res)
        print(f"wrote {os.path.join(args.out, 'fig6.csv')} and {os.path.join(args.out, 'fig6.png')}")
    if args.json:
        fits = {m: dict(res["fits"][m], censored_runs=res["censored"][m]) for m in gw.METHODS}
        fits["lem"]["schedule_end"] = res["lem_schedule_end"]
        payload = {"k": res["k"]}
        payload.update({m: [_num(v) for v in res[m]] for m in gw.METHODS})
        payload["fits"] = fits
        payload["lem_attempts"] = [None if a is None else _num(a) for a in res["lem_attempts"]]
        payload["lem_schedule_steps"] = [None if e is None else _num(e) for e in res["lem_schedule_end"]]
        payload.update({f"{m}_attempts": [_num(a) for a in res["attempts"][m]] for m in gw.METHODS if m != "lem"})
        payload["fits_attempts"] = res["fits_attempts"]
        print(json.dumps(payload))
    return 0
