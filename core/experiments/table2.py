"""Table 2 of paper 7a: servo (one and two controllers), the learned policy, the fuzzy
rules and random actions, judged by the evaluation protocol (core/experiments/evaluate.py)
side by side with the paper's figures; and the success of each by the start's approach
angle, on the uniform seen starts (how the 'paper' start set was calibrated).
"""
from __future__ import annotations

import math
import os

import numpy as np

from core.experiments.controllers import make_controller
from core.experiments.evaluate import approach_angle, draw_starts, evaluate
from core.experiments.policy import save_policy, train_policy
from core.experiments.rows import fixed_width, fmt_pct, summary_row, write_csv
from core.params import Params

PAPER_TABLE2 = {
    # controller: (success rate, mean steps, note)
    "servo1": (0.723, 64.3, "Table 2"),
    "servo2": (0.986, 73.2, "Table 2"),
    "learned": (0.785, 56.6, "Table 2"),
    "fuzzy": (0.785, 0.9 * 56.6, "7a: success 'not so different' from learned, steps 'about 10% shorter'"),
    "random": (float("nan"), float("nan"), "not in the paper"),
}
TABLE2_LABELS = {"servo1": "servo, one controller", "servo2": "servo, two controllers", "learned": "learning method",
                 "fuzzy": "fuzzy rules", "random": "random actions"}


def table2(q=None, episodes: int = 1000, seed: int = 0, starts: str = "paper", steps: int | None = None,
           out: str | None = None, progress=None, workers: int = 1,
           controllers=("servo1", "servo2", "learned", "fuzzy", "random"), robot: str = "ideal"):
    """Every controller evaluated on the same starts; the learned one is trained unless q
    is given. Returns rows (with ``success_seen``), files, the training summary and
    ``by_angle`` (``success_by_approach_angle`` on the seen starts)."""
    params = Params()
    meta = {}
    if q is None and "learned" in controllers:
        q, meta = train_policy(steps, seed, progress, workers)
        save_policy(out, "qtable.npz", q, meta)
    rows = []
    results = {}
    for name in controllers:
        c = make_controller(name, params, qtable=q if name == "learned" else None)
        results[name] = evaluate(c, episodes=episodes, seed=seed, starts=starts, params=params, robot=robot)
        s = results[name].summary()
        ps, pst, note = PAPER_TABLE2[name]
        rows.append(summary_row(s, controller=name, label=TABLE2_LABELS[name], paper_success=ps,
                                paper_steps=pst, paper_note=note))
    # by approach angle, on the uniform seen starts: how the 'paper' start set was calibrated
    seen = results if starts == "seen" else {
        name: evaluate(make_controller(name, params, qtable=q if name == "learned" else None), episodes=episodes,
                       seed=seed, starts="seen", params=params, robot=robot) for name in controllers}
    for row, name in zip(rows, controllers):
        row["success_seen"] = float(seen[name].summary()["success_rate"])
    by_angle = success_by_approach_angle(seen, draw_starts(episodes, seed, "seen", params), params)
    files = []
    if out:
        write_csv(os.path.join(out, "table2_by_angle.csv"), by_angle)
        files.append(os.path.join(out, "table2_by_angle.csv"))
        write_csv(os.path.join(out, "table2.csv"), rows)
        _plot_table2(os.path.join(out, "table2.png"), rows, episodes, seed, starts)
        files += [os.path.join(out, "table2.csv"), os.path.join(out, "table2.png")]
    return {"rows": rows, "files": files, "train": meta, "by_angle": by_angle}


ANGLE_BINS = (0, 10, 20, 30, 45, 60, 90, 180)


def success_by_approach_angle(results: dict, starts_drawn, params: Params | None = None) -> list[dict]:
    """Success of every controller by the approach angle of the start (``approach_angle``)."""
    robot, _, ball = starts_drawn
    ang = approach_angle(robot, ball, params)
    rows = []
    for lo, hi in zip(ANGLE_BINS, ANGLE_BINS[1:]):
        sel = (ang >= lo) & (ang < hi) if hi < 180 else (ang >= lo)
        row = {"approach_angle": f"{lo}-{hi}", "starts": int(sel.sum()), "share": float(sel.mean())}
        for name, res in results.items():
            row[name] = float((res.outcome[sel] == 1).mean()) if sel.any() else float("nan")
        rows.append(row)
    return rows


def by_angle_text(rows: list[dict]) -> str:
    """``success_by_approach_angle``'s rows as a fixed-width table."""
    names = [k for k in rows[0] if k not in ("approach_angle", "starts", "share")]
    head = ["approach angle (deg)", "starts"] + names
    lines = [[r["approach_angle"], f"{r['starts']} ({fmt_pct(r['share'])})"] + [fmt_pct(r[n]) for n in names]
             for r in rows]
    return fixed_width(head, lines)


def _plot_table2(path, rows, episodes, seed, starts):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [r["controller"] for r in rows]
    x = np.arange(len(rows))
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    succ = np.array([r["success"] for r in rows])
    err = np.array([[r["success"] - r["ci95_lo"] for r in rows], [r["ci95_hi"] - r["success"] for r in rows]])
    a1.bar(x, 100 * succ, color="0.6", label="ours (95% Wilson CI)")
    a1.errorbar(x, 100 * succ, yerr=100 * err, fmt="none", color="k", capsize=3)
    a1.plot(x, [100 * r["paper_success"] for r in rows], "r_", ms=20, mew=3, label="paper")
    a1.set_ylabel("success rate (%)")
    a1.set_ylim(0, 105)
    a2.bar(x - 0.2, [r["mean_time_steps"] for r in rows], 0.4, color="0.6", label="ours, 33 ms steps")
    a2.bar(x + 0.2, [r["mean_steps"] for r in rows], 0.4, color="0.85", label="ours, actions")
    a2.plot(x, [r["paper_steps"] for r in rows], "r_", ms=20, mew=3, label="paper")
    a2.set_ylabel("mean steps to the goal")
    finite = [v for r in rows if r["controller"] != "random" for v in (r["mean_time_steps"], r["paper_steps"])
              if not math.isnan(v)]
    top = 1.5 * max(finite) if finite else None
    if top:
        a2.set_ylim(0, top)
        for xi, r in zip(x, rows):
            if r["mean_time_steps"] > top:
                a2.text(xi - 0.2, 0.92 * top, f"{r['mean_time_steps']:.0f}", ha="center", fontsize=8)
    for a in (a1, a2):
        a.set_xticks(x, names)
        a.legend(fontsize=8)
    fig.suptitle(f"Table 2 (Asada et al. 1996, 7a): {episodes} attempts, seed {seed}, starts '{starts}'")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
