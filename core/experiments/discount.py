"""The discount factor (paper Fig 7 b/c): policies trained with several gammas, their
success and mean steps against gamma (evaluation protocol, core/experiments/evaluate.py),
and their trajectories from one start.
"""
from __future__ import annotations

import os

import numpy as np

from core.experiments.controllers import make_controller
from core.experiments.evaluate import draw_starts, evaluate, run_batch
from core.experiments.policy import save_policy, train_policy
from core.experiments.rows import summary_row, write_csv
from core.params import Params
from core.sim.topview import draw_field


def gamma(gammas=(0.6, 0.8, 0.95), episodes: int = 1000, seed: int = 0, starts: str = "paper",
          steps: int | None = None, out: str | None = None, progress=None, workers: int = 1,
          qtables: dict | None = None):
    """Policies trained with each gamma; success and mean steps against gamma; trajectories of
    every policy from one start (Fig 7 b/c). The start shown is chosen by a rule (it is an
    illustration): among the starts from which every policy scores, each within its own 90th
    percentile of primitives to the goal (no long dithering), the one where the largest and
    the smallest gamma differ most."""
    params = Params()
    qtables = dict(qtables or {})
    results = {}
    last_shift = {}
    for g in gammas:
        if g not in qtables:
            qtables[g], meta = train_policy(steps, seed, progress, workers, gamma=float(g))
            save_policy(out, f"qtable_gamma{g:g}.npz", qtables[g], meta)
            # a high gamma makes Eqn 8's epsilon small: LEM shifts late, and the last sets get little training
            last_shift[g] = meta["shifts"][-1]["step"] if meta.get("shifts") else None
        c = make_controller("learned", params, qtable=qtables[g])
        results[g] = evaluate(c, episodes=episodes, seed=seed, starts=starts, params=params)
    rows = [summary_row(results[g].summary(), gamma=g, last_lem_shift=last_shift.get(g)) for g in gammas]
    lo, hi = min(gammas), max(gammas)
    ok = []
    for g in gammas:
        goal = results[g].outcome == 1
        p90 = np.percentile(results[g].primitives[goal], 90) if goal.any() else -1
        ok.append(goal & (results[g].primitives <= p90))
    all_goal = np.all(ok, axis=0)
    pick = None
    if all_goal.any():
        diff = np.where(all_goal, results[hi].primitives - results[lo].primitives, -10**9)
        pick = int(np.argmax(diff))
    trails = {}
    if pick is not None:
        robot, theta, ball = (a[pick:pick + 1] for a in draw_starts(pick + 1, seed, starts, params))
        for g in gammas:
            c = make_controller("learned", params, qtable=qtables[g])
            got = run_batch(c, robot, theta, ball, params, seed=seed, record=[0])
            trails[g] = {"trail": got["trails"][0], "outcome": int(got["outcome"][0]),
                         "actions": int(got["actions"][0]), "primitives": int(got["primitives"][0])}
    for r in rows:
        t = trails.get(r["gamma"])
        r.update(shown_start=pick, shown_actions=t["actions"] if t else None,
                 shown_primitives=t["primitives"] if t else None)
    files = []
    if out:
        write_csv(os.path.join(out, "gamma.csv"), rows)
        _plot_gamma(os.path.join(out, "gamma.png"), rows, trails, params, episodes, seed)
        files = [os.path.join(out, "gamma.csv"), os.path.join(out, "gamma.png")]
    return {"rows": rows, "files": files, "shown_start": pick, "trails": trails}


def _plot_gamma(path, rows, trails, params, episodes, seed):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gs = [r["gamma"] for r in rows]
    n_pics = len(trails)
    fig = plt.figure(figsize=(4 + 3.2 * max(n_pics, 1), 6.5))
    grid = fig.add_gridspec(2, max(n_pics, 2))
    a1 = fig.add_subplot(grid[0, : max(n_pics, 2) // 2])
    a2 = fig.add_subplot(grid[0, max(n_pics, 2) // 2:])
    succ = np.array([r["success"] for r in rows])
    err = np.array([[r["success"] - r["ci95_lo"] for r in rows], [r["ci95_hi"] - r["success"] for r in rows]])
    a1.errorbar(gs, 100 * succ, yerr=100 * err, fmt="o-", color="k", capsize=3)
    a1.set_xlabel("discount factor gamma")
    a1.set_ylabel("success rate (%)")
    a2.plot(gs, [r["mean_time_steps"] for r in rows], "o-", color="k", label="33 ms steps")
    a2.plot(gs, [r["mean_steps"] for r in rows], "s--", color="0.5", label="actions")
    a2.set_xlabel("discount factor gamma")
    a2.set_ylabel("mean steps to the goal")
    a2.legend(fontsize=8)
    half = params.field.half
    edge = half + 20 * params.field.field_size / (320 - 2 * 20)  # draw_field's 20 px margin, in metres
    for j, (g, t) in enumerate(trails.items()):
        tr = t["trail"]
        img = draw_field(tr["robot"][-1], tr["theta"][-1], tr["ball"][-1], params, size=320,
                         trails=[[tuple(p) for p in tr["robot"]]])
        ax = fig.add_subplot(grid[1, j])
        ax.imshow(img, extent=(-edge, edge, -edge, edge))
        ax.plot(tr["ball"][:, 0], tr["ball"][:, 1], "-", color="magenta", lw=1)
        ax.plot(*tr["robot"][0], "o", color="yellow", ms=4)
        ax.plot(*tr["ball"][0], "o", color="magenta", ms=4)
        ax.set_xlim(-edge, edge)
        ax.set_ylim(-edge, edge)
        ax.set_axis_off()
        outcome = {1: "goal", 2: "out", 3: "timeout"}[t["outcome"]]
        ax.set_title(f"gamma {g:g}: {outcome}, {t['actions']} actions, {t['primitives']} steps", fontsize=8)
    fig.suptitle(f"Discount factor (Fig 7 b/c): {episodes} attempts, seed {seed}; trajectories from one start "
                 "(robot yellow, ball magenta, dots at the start)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
