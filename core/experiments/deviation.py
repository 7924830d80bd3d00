"""The state-action deviation problem (paper 4.2, Fig 3): state-change actions against
one-primitive actions, trained on the same step budget with the same LEM schedule.

Three policies a seed, each trained by ``core.learning.training.Trainer`` (default
curriculum, LEM on goal size with its thresholds, the LEM check every dt updates as
always) and evaluated by the evaluation protocol (core/experiments/evaluate.py) with its
own action mode on that seed's 'paper' starts:

* ``state-change``: the paper's cure, an action repeats its primitive until the state
  changes, Eqn 3 once it has (gamma 0.8 per action);
* ``primitive``: one action is one 33 ms primitive, Eqn 3 per primitive, same gamma
  (0.8 per primitive);
* ``primitive-matched-gamma``: one-primitive actions with gamma_p = gamma ** (1 / k),
  k the mean primitives per action of that seed's state-change run, so that gamma per
  state change is about the same as there.

The share of self-loops (s' == s) is measured twice: over training's updates (what
Eqn 3 was fed) and over the evaluation's actions. The learning curve is the trainer's
``sum_max_q`` (max Q summed over S1+S2+S3) at every LEM check.

Over several seeds (``seeds``) each run's success is the mean of the seeds' success
rates with the Student-t 95% interval over seeds, widened where Wilson's interval over
all the seeds' attempts pooled reaches further (seeds that all score alike, 0% say, give
a t interval of no width) and clipped to 0-100%; with one seed it is that seed's rate
with Wilson's interval over its attempts. Mean steps are over every
successful attempt of every seed; self-loop shares, k, gamma_p and LEM shifts are means
over seeds.
"""
from __future__ import annotations

import math
import os
from dataclasses import replace

import numpy as np

from core.experiments.controllers import make_controller
from core.experiments.evaluate import evaluate, wilson_interval
from core.experiments.rows import fixed_width, fmt_num, fmt_pct, summary_row, write_csv
from core.experiments.sweep.stats import mean_ci
from core.learning.config import TrainConfig
from core.learning.training import Trainer
from core.params import Params

RUNS = ("state-change", "primitive", "primitive-matched-gamma")
RUN_ACTIONS = {"state-change": "state-change", "primitive": "primitive", "primitive-matched-gamma": "primitive"}
SUMMARY_KEYS = ("success_rate", "ci95", "mean_steps")  # the --json line, per run
CURVE_POINTS = 200  # the mean learning curve over seeds, on this many common steps


def _train(cfg: TrainConfig, name: str, progress=None):
    trainer = Trainer(cfg.validate())
    try:
        summary = trainer.run(progress=(lambda t: progress(name, t)) if progress else None)
    finally:
        trainer.close()
    return trainer, summary


def _one_seed(base: TrainConfig, episodes: int, starts: str, params: Params, progress=None) -> dict:
    """The three runs of one seed (``base.seed``): rows, curves, k, gamma_p."""
    seed = base.seed
    trained = {"state-change": _train(replace(base, actions="state-change"), f"state-change, seed {seed}",
                                      progress)}
    sc = trained["state-change"][0]
    k = sc.primitives / sc.updates if sc.updates else 1.0  # primitives per state-change action
    gamma_p = base.gamma ** (1.0 / max(k, 1.0))
    gammas = {"state-change": base.gamma, "primitive": base.gamma, "primitive-matched-gamma": gamma_p}
    trained["primitive"] = _train(replace(base, actions="primitive"), f"primitive, seed {seed}", progress)
    trained["primitive-matched-gamma"] = _train(replace(base, actions="primitive", gamma=gamma_p),
                                                f"primitive-matched-gamma, seed {seed}", progress)
    rows, curves, summaries = [], {}, {}
    for name in RUNS:
        trainer, summary = trained[name]
        res = evaluate(make_controller("learned", params, qtable=trainer.q), episodes=episodes, seed=seed,
                       starts=starts, params=params, actions=RUN_ACTIONS[name])
        s = res.summary()
        summaries[name] = s
        curves[name] = [(int(m["step"]), float(m["sum_max_q"])) for m in trainer.metrics]
        rows.append(summary_row(s, run=name, seed=seed, actions=RUN_ACTIONS[name], gamma=gammas[name],
                                train_self_loop_share=summary["self_loop_share"],
                                eval_self_loop_share=res.self_loop_share(), train_steps=summary["steps"],
                                train_updates=summary["updates"], lem_shifts=len(summary["shifts"]),
                                final_sum_max_q=summary["sum_max_q"]))
    return {"rows": rows, "curves": curves, "summaries": summaries, "k": k, "gamma_p": gamma_p}


def _pooled(rows: list[dict], key: str) -> float:
    """The mean of ``key`` (a mean over successful attempts) over every goal of every row."""
    goals = sum(r["goals"] for r in rows if r["goals"])
    if not goals:
        return math.nan
    return sum(r[key] * r["goals"] for r in rows if r["goals"]) / goals


def _mean(rows: list[dict], key: str) -> float:
    x = [float(r[key]) for r in rows if r[key] is not None and not math.isnan(float(r[key]))]
    return float(np.mean(x)) if x else math.nan


def aggregate(seed_rows: list[dict]) -> list[dict]:
    """One row a run over the seeds of ``seed_rows`` (see the module docstring)."""
    out = []
    for name in RUNS:
        rows = [r for r in seed_rows if r["run"] == name]
        goals, episodes = sum(r["goals"] for r in rows), sum(r["episodes"] for r in rows)
        w_lo, w_hi = wilson_interval(goals, episodes)  # every attempt of every seed pooled
        if len(rows) == 1:
            lo, hi, ci_over = w_lo, w_hi, "attempts"
        else:  # seeds that all score alike give a t interval of no width: never narrower than Wilson's
            ci = mean_ci([r["success"] for r in rows])
            lo, hi = max(0.0, min(ci["ci95_low"], w_lo)), min(1.0, max(ci["ci95_high"], w_hi))
            ci_over = "seeds"
        out.append({
            "run": name, "actions": RUN_ACTIONS[name], "seeds": len(rows), "gamma": _mean(rows, "gamma"),
            "success": _mean(rows, "success"), "ci95_lo": lo, "ci95_hi": hi, "ci_over": ci_over,
            "success_min": min(r["success"] for r in rows), "success_max": max(r["success"] for r in rows),
            "mean_steps": _pooled(rows, "mean_steps"), "mean_time_steps": _pooled(rows, "mean_time_steps"),
            "train_self_loop_share": _mean(rows, "train_self_loop_share"),
            "eval_self_loop_share": _mean(rows, "eval_self_loop_share"), "lem_shifts": _mean(rows, "lem_shifts"),
            "final_sum_max_q": _mean(rows, "final_sum_max_q"), "goals": goals,
            "outs": sum(r["outs"] for r in rows), "timeouts": sum(r["timeouts"] for r in rows),
            "episodes": episodes, "ci95_pooled_lo": w_lo, "ci95_pooled_hi": w_hi})
    return out


def mean_curve(curves: list[list[tuple[int, float]]], steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The mean over seeds of learning curves sampled at different steps, on a common grid of
    ``CURVE_POINTS`` steps (each curve linearly interpolated, held flat past its ends)."""
    grid = np.linspace(0.0, float(steps), CURVE_POINTS)
    ys = [np.interp(grid, [s for s, _ in c], [v for _, v in c]) for c in curves if c]
    return grid, (np.mean(ys, axis=0) if ys else np.full(CURVE_POINTS, np.nan))


def json_summary(rows: list[dict]) -> dict:
    """{run: {"success_rate", "ci95", "mean_steps"}} of aggregated rows; NaN (no goal) as None."""
    def plain(v):
        return None if isinstance(v, float) and math.isnan(v) else v

    return {r["run"]: {"success_rate": plain(r["success"]), "ci95": [plain(r["ci95_lo"]), plain(r["ci95_hi"])],
                       "mean_steps": plain(r["mean_steps"])} for r in rows}


def deviation(episodes: int = 1000, seed: int = 0, starts: str = "paper", steps: int | None = None,
              fields: int | None = None, out: str | None = None, progress=None, workers: int = 1,
              seeds=None) -> dict:
    """Train and evaluate the three policies of ``RUNS`` for every seed of ``seeds`` (default:
    ``seed`` alone). Returns ``rows`` (one a run, over the seeds), ``seed_rows``, ``curves``
    ({run: {seed: [(step, sum max Q)]}}), ``summaries`` (``json_summary``), ``k`` and
    ``gamma_p`` (means over seeds), ``ks`` ({seed: k}), ``seeds``, ``files``.
    ``progress(name, trainer)`` is called while each trains."""
    seeds = [int(seed)] if seeds is None else [int(s) for s in seeds]
    if not seeds:
        raise ValueError("no seeds given")
    params = Params()
    base = TrainConfig(workers=workers)
    if steps is not None:
        base = replace(base, steps=int(steps))
    if fields is not None:
        base = replace(base, fields=int(fields))
    seed_rows, curves, ks, gps = [], {n: {} for n in RUNS}, {}, {}
    for s in seeds:
        one = _one_seed(replace(base, seed=s), episodes, starts, params, progress)
        seed_rows += one["rows"]
        for n in RUNS:
            curves[n][s] = one["curves"][n]
        ks[s], gps[s] = one["k"], one["gamma_p"]
    rows = aggregate(seed_rows)
    res = {"rows": rows, "seed_rows": seed_rows, "curves": curves, "summaries": json_summary(rows),
           "k": float(np.mean(list(ks.values()))), "gamma_p": float(np.mean(list(gps.values()))), "ks": ks,
           "seeds": seeds, "steps": base.steps, "episodes": episodes, "starts": starts, "files": []}
    if out:
        os.makedirs(out, exist_ok=True)
        write_csv(os.path.join(out, "deviation.csv"), rows)
        write_csv(os.path.join(out, "deviation_seeds.csv"), seed_rows)
        write_csv(os.path.join(out, "deviation_curves.csv"),
                  [{"run": n, "seed": sd, "step": st, "sum_max_q": v} for n in RUNS for sd in seeds
                   for st, v in curves[n][sd]])
        _plot(os.path.join(out, "deviation.png"), res)
        res["files"] = [os.path.join(out, f) for f in ("deviation.csv", "deviation_seeds.csv",
                                                        "deviation_curves.csv", "deviation.png")]
    return res


def rows_text(rows: list[dict]) -> str:
    """A fixed-width table of the three runs (aggregated rows: success and CI over seeds)."""
    head = ["run", "seeds", "gamma", "success", "95% CI", "actions", "time steps", "s'==s (train)",
            "s'==s (eval)", "LEM shifts"]
    lines = [[r["run"], str(r["seeds"]), f"{r['gamma']:.4f}", fmt_pct(r["success"]),
              f"{fmt_pct(r['ci95_lo'])}-{fmt_pct(r['ci95_hi'])}", fmt_num(r["mean_steps"]),
              fmt_num(r["mean_time_steps"]), fmt_pct(r["train_self_loop_share"]), fmt_pct(r["eval_self_loop_share"]),
              fmt_num(r["lem_shifts"])] for r in rows]
    return fixed_width(head, lines)


def seed_rows_text(seed_rows: list[dict]) -> str:
    """Success of every run on every seed."""
    head = ["seed"] + list(RUNS)
    seeds = list(dict.fromkeys(r["seed"] for r in seed_rows))
    by = {(r["seed"], r["run"]): r for r in seed_rows}
    return fixed_width(head, [[str(sd)] + [fmt_pct(by[(sd, n)]["success"]) for n in RUNS] for sd in seeds])


def _diff(a: float, b: float) -> str:
    if math.isnan(a) or math.isnan(b):
        return "cannot be compared"
    return f"{100 * (a - b):+.1f} points"


def comparison_text(res: dict) -> str:
    """One paragraph: what each comparison shows, read from the figures."""
    r = {row["run"]: row for row in res["rows"]}
    sc, p, pm = r["state-change"], r["primitive"], r["primitive-matched-gamma"]
    over = f"mean over {len(res['seeds'])} seeds" if len(res["seeds"]) > 1 else f"seed {res['seeds'][0]}"
    return (
        f"({over}) Self-loops: with one-primitive actions {fmt_pct(p['train_self_loop_share'])} of training's "
        f"updates leave the state unchanged, against {fmt_pct(sc['train_self_loop_share'])} with state-change "
        f"actions (paper 4.2: most one-primitive transitions are self-loops). Same gamma per primitive (primitive vs "
        f"state-change): success {fmt_pct(p['success'])} vs {fmt_pct(sc['success'])} "
        f"({_diff(p['success'], sc['success'])}); with 0.8 per 33 ms the goal reward is discounted away over the "
        f"k = {res['k']:.2f} primitives a state change takes, so this mixes the deviation problem with a far shorter "
        f"horizon. Matched gamma (gamma_p = 0.8^(1/k) = {res['gamma_p']:.4f}, the same discount per state change): "
        f"success {fmt_pct(pm['success'])} vs {fmt_pct(sc['success'])} ({_diff(pm['success'], sc['success'])}); "
        f"what remains is the deviation problem itself (self-loop updates with their variance, k times more updates "
        f"per step, LEM checks k times as often). Matched vs same gamma: {_diff(pm['success'], p['success'])}: "
        f"{_verdict(sc['success'], p['success'], pm['success'])}.")


def _verdict(sc: float, p: float, pm: float) -> str:
    """What the matched-gamma run says about the gap between state-change and primitive."""
    if any(math.isnan(v) for v in (sc, p, pm)):
        return "cannot be told"
    if sc - p <= 0.0:
        return "one-primitive actions lost nothing here, so there is no gap to explain"
    if pm - p >= 0.5 * (sc - p):
        return "the matched discount closes most of the gap, so much of it was the shorter horizon"
    return ("the matched discount does not close the gap, so it is not only discounting: it is the deviation "
            "problem itself")


def _plot(path: str, res: dict) -> None:
    """One figure: success with its CI (and each seed), mean steps to the goal, the self-loop
    share, and the learning curve (sum of max Q; each seed thin, their mean thick)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, seed_rows, curves = res["rows"], res["seed_rows"], res["curves"]
    fig, ((a1, a2), (a3, a4)) = plt.subplots(2, 2, figsize=(11, 8))
    names = [r["run"] for r in rows]
    x = np.arange(len(rows))
    colors = ["k", "0.5", "0.75"]
    succ = [100 * r["success"] for r in rows]
    err = [[100 * (r["success"] - r["ci95_lo"]) for r in rows], [100 * (r["ci95_hi"] - r["success"]) for r in rows]]
    a1.bar(x, succ, yerr=err, capsize=4, color=colors)
    for i, name in enumerate(names):
        pts = [100 * r["success"] for r in seed_rows if r["run"] == name]
        a1.plot(np.full(len(pts), i + 0.25), pts, "o", ms=3, color="C3", label="one seed" if i == 0 else None)
    a1.set_xticks(x, names, fontsize=8)
    ci_over = "over seeds" if rows[0]["ci_over"] == "seeds" else "over attempts"
    a1.set_ylabel(f"success on 'paper' starts (%), 95% CI {ci_over}")
    a1.set_ylim(0, 100)
    a1.legend(fontsize=8)
    w = 0.38
    a2.bar(x - w / 2, [r["mean_steps"] for r in rows], w, color="k", label="actions (state steps)")
    a2.bar(x + w / 2, [r["mean_time_steps"] for r in rows], w, color="0.6", label="time steps (33 ms)")
    a2.set_xticks(x, names, fontsize=8)
    a2.set_ylabel("mean steps to the goal (successful attempts)")
    a2.legend(fontsize=8)
    a3.bar(x - w / 2, [100 * r["train_self_loop_share"] for r in rows], w, color="k", label="training's updates")
    a3.bar(x + w / 2, [100 * r["eval_self_loop_share"] for r in rows], w, color="0.6", label="evaluation's actions")
    a3.set_xticks(x, names, fontsize=8)
    a3.set_ylabel("actions that leave the state unchanged, s' == s (%)")
    a3.set_ylim(0, 100)
    a3.legend(fontsize=8)
    for name, color in zip(names, ("k", "C0", "C1")):
        for c in curves[name].values():
            if c:
                a4.plot([s / 1e6 for s, _ in c], [v for _, v in c], color=color, lw=0.5, alpha=0.35)
        grid, mean = mean_curve(list(curves[name].values()), res["steps"])
        a4.plot(grid / 1e6, mean, color=color, lw=2, label=name)
    a4.set_xlabel("time steps (M, 33 ms primitives over all fields)")
    a4.set_ylabel("sum of max Q over S1+S2+S3")
    a4.legend(fontsize=8)
    seeds = res["seeds"]
    if len(seeds) == 1:
        which = f"seed {seeds[0]}"
    elif seeds == list(range(seeds[0], seeds[-1] + 1)):
        which = f"{len(seeds)} seeds ({seeds[0]}..{seeds[-1]})"
    else:
        which = f"{len(seeds)} seeds ({','.join(map(str, seeds))})"
    fig.suptitle(f"State-action deviation (paper 4.2, Fig 3), {which}, "
                 f"{res['steps'] / 1e6:g}M steps each: k = {res['k']:.2f} primitives per state change, "
                 f"gamma_p = {res['gamma_p']:.4f}; {res['episodes']} '{res['starts']}' starts a seed", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
