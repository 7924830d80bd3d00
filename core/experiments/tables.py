"""Experiments that judge controllers with the evaluation protocol (core/experiments/evaluate.py).

* ``table2``: servo (one and two controllers), the learned policy, the fuzzy rules and
  random actions side by side with paper Table 2 (7a);
* ``delay``: the learned policy with 0 and 2 frames of sensor delay (7b-2);
* ``sim2real``: trained with the geometric mapper, evaluated through the rendered
  image (vision mapper) with the paper's noise (6.2);
* ``gamma``: policies trained with several discount factors, success and mean steps
  against gamma, and their trajectories from one start (Fig 7 b/c).

Each function returns ``{"rows": [...], "files": [...]}``; rows are flat dicts (one CSV
line each) carrying the paper's figure beside ours. ``table_text`` formats rows.
Policies the experiments need are trained with ``core.learning.training.Trainer`` unless a
Q-table is passed in.
"""
from __future__ import annotations

import csv
import math
import os
from dataclasses import replace

import numpy as np

from core.experiments.controllers import make_controller
from core.experiments.evaluate import approach_angle, draw_starts, evaluate, run_batch
from core.files.qtable import save_qtable
from core.learning.config import TrainConfig
from core.learning.training import Trainer
from core.params import Params
from core.sim.topview import draw_field

PAPER_TABLE2 = {
    # controller: (success rate, mean steps, note)
    "servo1": (0.723, 64.3, "Table 2"),
    "servo2": (0.986, 73.2, "Table 2"),
    "learned": (0.785, 56.6, "Table 2"),
    "fuzzy": (0.785, 0.9 * 56.6, "7a: success 'not so different' from learned, steps 'about 10% shorter'"),
    "random": (float("nan"), float("nan"), "not in the paper"),
}
PAPER_DELAY = {0: 0.75, 2: 0.60}
PAPER_SIM2REAL = {"simulation": 0.785, "real robot": 0.60}
TABLE2_LABELS = {"servo1": "servo, one controller", "servo2": "servo, two controllers", "learned": "learning method",
                 "fuzzy": "fuzzy rules", "random": "random actions"}


# -------------------------------------------------------------- policies
def train_policy(steps: int | None = None, seed: int = 0, progress=None, workers: int = 1, **overrides):
    """Train a Q-table with the default TrainConfig (LEM on goal size) changed by overrides;
    returns (q, summary)."""

    cfg = TrainConfig(seed=seed, workers=workers, **overrides)
    if steps is not None:
        cfg = replace(cfg, steps=int(steps))
    trainer = Trainer(cfg.validate())
    try:
        summary = trainer.run(progress=progress)
    finally:
        trainer.close()
    return trainer.q.copy(), summary


def _save_q(out, name, q, meta):
    if out:

        save_qtable(os.path.join(out, name), q, meta=meta)



# ------------------------------------------------------------------ rows
def _row(summary: dict, **extra) -> dict:
    lo, hi = summary["ci95"]
    row = dict(extra)
    row.update(success=summary["success_rate"], ci95_lo=lo, ci95_hi=hi, mean_steps=summary["mean_steps"],
               mean_time_steps=summary["mean_time_steps"], goals=summary["goals"], outs=summary["outs"],
               timeouts=summary["timeouts"], episodes=summary["episodes"])
    return row


def write_csv(path: str, rows: list[dict]) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    cols = list(dict.fromkeys(k for r in rows for k in r))
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({k: _fmt_csv(v) for k, v in r.items()})


def _fmt_csv(v):
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return v


def _pct(x):
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}%"


def _num(x):
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.1f}"


def table_text(rows: list[dict], key_cols: list[str], paper_cols: list[tuple[str, str]] = ()) -> str:
    """A fixed-width table: key columns, ours (success, CI, steps), then the paper's columns."""
    head = key_cols + ["success", "95% CI", "steps", "time steps", "goal/out/timeout"] + [h for _, h in paper_cols]
    lines = []
    for r in rows:
        cells = [str(r[k]) for k in key_cols]
        cells += [_pct(r["success"]), f"{_pct(r['ci95_lo'])}-{_pct(r['ci95_hi'])}", _num(r["mean_steps"]),
                  _num(r["mean_time_steps"]), f"{r['goals']}/{r['outs']}/{r['timeouts']}"]
        for k, _ in paper_cols:
            v = r.get(k)
            cells.append(_pct(v) if "success" in k else _num(v) if isinstance(v, float) else str(v or "-"))
        lines.append(cells)
    widths = [max(len(h), *(len(c[i]) for c in lines)) for i, h in enumerate(head)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    out = [fmt.format(*head), fmt.format(*("-" * w for w in widths))]
    out += [fmt.format(*c) for c in lines]
    return "\n".join(out)


# ---------------------------------------------------------------- table 2
def table2(q=None, episodes: int = 1000, seed: int = 0, starts: str = "paper", steps: int | None = None,
           out: str | None = None, progress=None, workers: int = 1,
           controllers=("servo1", "servo2", "learned", "fuzzy", "random")):
    params = Params()
    meta = {}
    if q is None and "learned" in controllers:
        q, meta = train_policy(steps, seed, progress, workers)
        _save_q(out, "qtable.npz", q, meta)
    rows = []
    results = {}
    for name in controllers:
        c = make_controller(name, params, qtable=q if name == "learned" else None)
        results[name] = evaluate(c, episodes=episodes, seed=seed, starts=starts, params=params)
        s = results[name].summary()
        ps, pst, note = PAPER_TABLE2[name]
        rows.append(_row(s, controller=name, label=TABLE2_LABELS[name], paper_success=ps, paper_steps=pst,
                         paper_note=note))
    # by approach angle, on the uniform seen starts: how the 'paper' start set was calibrated
    seen = results if starts == "seen" else {
        name: evaluate(make_controller(name, params, qtable=q if name == "learned" else None), episodes=episodes,
                       seed=seed, starts="seen", params=params) for name in controllers}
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
    names = [k for k in rows[0] if k not in ("approach_angle", "starts", "share")]
    head = ["approach angle (deg)", "starts"] + names
    lines = [[r["approach_angle"], f"{r['starts']} ({_pct(r['share'])})"] + [_pct(r[n]) for n in names] for r in rows]
    widths = [max(len(h), *(len(c[i]) for c in lines)) for i, h in enumerate(head)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join([fmt.format(*head), fmt.format(*("-" * w for w in widths))] + [fmt.format(*c) for c in lines])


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


# ------------------------------------------------------------------ delay
def delay(q=None, q_delayed=None, episodes: int = 1000, seed: int = 0, starts: str = "paper", frames: int = 2,
          steps: int | None = None, out: str | None = None, progress=None, workers: int = 1,
          train_delayed: bool = True):
    """The policy trained without delay, evaluated with 0 and ``frames`` frames of delay; and
    (train_delayed) a policy trained with the delay, evaluated the same two ways. The paper's
    sentence fits two readings; the table shows both (docs/evaluation.md)."""
    params = Params()
    policies = {}
    if q is None:
        q, meta = train_policy(steps, seed, progress, workers)
        _save_q(out, "qtable.npz", q, meta)
    policies[0] = q
    if q_delayed is None and train_delayed:
        q_delayed, meta = train_policy(steps, seed, progress, workers, delay_frames=frames)
        _save_q(out, f"qtable_delay{frames}.npz", q_delayed, meta)
    if q_delayed is not None:
        policies[frames] = q_delayed
    reading_a = {(0, frames): PAPER_DELAY[0], (frames, frames): PAPER_DELAY[2]}  # both on a delayed robot
    reading_b = {(0, 0): PAPER_DELAY[0], (0, frames): PAPER_DELAY[2]}           # one policy, with/without delay
    rows = []
    for trained, qq in policies.items():
        for ev in (0, frames):
            c = make_controller("learned", params, qtable=qq)
            s = evaluate(c, episodes=episodes, seed=seed, starts=starts, delay_frames=ev, params=params).summary()
            rows.append(_row(s, trained_delay=trained, eval_delay=ev,
                             paper_success_a=reading_a.get((trained, ev), float("nan")),
                             paper_success_b=reading_b.get((trained, ev), float("nan"))))
    files = []
    if out:
        write_csv(os.path.join(out, "delay.csv"), rows)
        _plot_bars(os.path.join(out, "delay.png"), rows,
                   [f"trained {r['trained_delay']}\nevaluated {r['eval_delay']}" for r in rows],
                   {"paper (reading A)": "paper_success_a", "paper (reading B)": "paper_success_b"},
                   f"Sensor delay (7b-2), frames of 33 ms: {episodes} attempts, seed {seed}")
        files = [os.path.join(out, "delay.csv"), os.path.join(out, "delay.png")]
    return {"rows": rows, "files": files}


def _plot_bars(path, rows, labels, paper_keys: dict, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.arange(len(rows))
    succ = np.array([r["success"] for r in rows])
    err = np.array([[r["success"] - r["ci95_lo"] for r in rows], [r["ci95_hi"] - r["success"] for r in rows]])
    fig, ax = plt.subplots(figsize=(max(5, 1.6 * len(rows)), 4))
    ax.bar(x, 100 * succ, color="0.6", label="ours (95% Wilson CI)")
    ax.errorbar(x, 100 * succ, yerr=100 * err, fmt="none", color="k", capsize=3)
    for (name, key), marker in zip(paper_keys.items(), ("r_", "b_")):
        ax.plot(x, [100 * r.get(key, float("nan")) for r in rows], marker, ms=22, mew=3, label=name)
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 105)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------- sim2real
def sim2real(q=None, episodes: int = 500, seed: int = 0, starts: str = "paper", steps: int | None = None,
             out: str | None = None, progress=None, workers: int = 1):
    """One policy trained with the geometric mapper, evaluated through: the geometric mapper
    (simulation), the rendered image (vision), and the image with the paper's noise."""
    params = Params()
    if q is None:
        q, meta = train_policy(steps, seed, progress, workers)
        _save_q(out, "qtable.npz", q, meta)
    conditions = [("geometric", "none", "simulation (exact projection)", PAPER_SIM2REAL["simulation"]),
                  ("vision", "none", "rendered image, no noise", float("nan"))]
    try:
        conditions += [("geometric", "paper", "exact projection + paper noise", float("nan")),
                       ("vision", "paper", "rendered image + paper noise", PAPER_SIM2REAL["real robot"])]
    except ValueError:
        pass  # noise not available yet: the noiseless rows only
    rows = []
    for mapper, noise, label, paper in conditions:
        c = make_controller("learned", params, qtable=q)
        s = evaluate(c, episodes=episodes, seed=seed, starts=starts, mapper=mapper, noise=noise,
                     params=params).summary()
        rows.append(_row(s, mapper=mapper, noise=noise, condition=label, paper_success=paper,
                         paper_note="real robot, ~100 attempts" if noise == "paper" and mapper == "vision"
                         else ("Table 2 simulation" if mapper == "geometric" and noise == "none" else "")))
    files = []
    if out:
        write_csv(os.path.join(out, "sim2real.csv"), rows)
        _plot_bars(os.path.join(out, "sim2real.png"), rows, [f"{r['mapper']}\nnoise {r['noise']}" for r in rows],
                   {"paper": "paper_success"}, f"Simulation to real (6.2): {episodes} attempts, seed {seed}")
        files = [os.path.join(out, "sim2real.csv"), os.path.join(out, "sim2real.png")]
    return {"rows": rows, "files": files}


# ------------------------------------------------------------------ gamma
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
            _save_q(out, f"qtable_gamma{g:g}.npz", qtables[g], meta)
            # a high gamma makes Eqn 8's epsilon small: LEM shifts late, and the last sets get little training
            last_shift[g] = meta["shifts"][-1]["step"] if meta.get("shifts") else None
        c = make_controller("learned", params, qtable=qtables[g])
        results[g] = evaluate(c, episodes=episodes, seed=seed, starts=starts, params=params)
    rows = [_row(results[g].summary(), gamma=g, last_lem_shift=last_shift.get(g)) for g in gammas]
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
