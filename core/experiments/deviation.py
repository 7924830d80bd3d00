"""The state-action deviation problem (paper 4.2, Fig 3): state-change actions against
one-primitive actions, trained on the same step budget with the same LEM schedule.

Three policies, each trained by ``core.learning.training.Trainer`` (default curriculum,
LEM on goal size, the LEM check every dt updates as always) and evaluated by the
evaluation protocol (core/experiments/evaluate.py) with its own action mode:

* ``state-change``: the paper's cure, an action repeats its primitive until the state
  changes, Eqn 3 once it has (gamma 0.8 per action);
* ``primitive``: one action is one 33 ms primitive, Eqn 3 per primitive, same gamma
  (0.8 per primitive);
* ``primitive-matched-gamma``: one-primitive actions with gamma_p = gamma ** (1 / k),
  k the mean primitives per action of the state-change run, so that gamma per state
  change is about the same as there.

The share of self-loops (s' == s) is measured twice: over training's updates (what
Eqn 3 was fed) and over the evaluation's actions. The learning curve is the trainer's
``sum_max_q`` (max Q summed over S1+S2+S3) at every LEM check.
"""
from __future__ import annotations

import math
import os
from dataclasses import replace

from core.experiments.controllers import make_controller
from core.experiments.evaluate import evaluate
from core.experiments.rows import fmt_num, fmt_pct, summary_row, write_csv
from core.learning.config import TrainConfig
from core.learning.training import Trainer
from core.params import Params

RUNS = ("state-change", "primitive", "primitive-matched-gamma")
RUN_ACTIONS = {"state-change": "state-change", "primitive": "primitive", "primitive-matched-gamma": "primitive"}


def _train(cfg: TrainConfig, name: str, progress=None):
    trainer = Trainer(cfg.validate())
    try:
        summary = trainer.run(progress=(lambda t: progress(name, t)) if progress else None)
    finally:
        trainer.close()
    return trainer, summary


def deviation(episodes: int = 1000, seed: int = 0, starts: str = "paper", steps: int | None = None,
              fields: int | None = None, out: str | None = None, progress=None, workers: int = 1) -> dict:
    """Train and evaluate the three policies of ``RUNS``; returns rows, curves, k, gamma_p, files.
    ``progress(name, trainer)`` is called while each trains."""
    params = Params()
    base = TrainConfig(seed=seed, workers=workers)
    if steps is not None:
        base = replace(base, steps=int(steps))
    if fields is not None:
        base = replace(base, fields=int(fields))
    trained = {"state-change": _train(replace(base, actions="state-change"), "state-change", progress)}
    sc = trained["state-change"][0]
    k = sc.primitives / sc.updates if sc.updates else 1.0  # primitives per state-change action
    gamma_p = base.gamma ** (1.0 / max(k, 1.0))
    gammas = {"state-change": base.gamma, "primitive": base.gamma, "primitive-matched-gamma": gamma_p}
    trained["primitive"] = _train(replace(base, actions="primitive"), "primitive", progress)
    trained["primitive-matched-gamma"] = _train(replace(base, actions="primitive", gamma=gamma_p),
                                                "primitive-matched-gamma", progress)
    rows, curves, summaries = [], {}, {}
    for name in RUNS:
        trainer, summary = trained[name]
        res = evaluate(make_controller("learned", params, qtable=trainer.q), episodes=episodes, seed=seed,
                       starts=starts, params=params, actions=RUN_ACTIONS[name])
        s = res.summary()
        summaries[name] = s
        curves[name] = [(int(m["step"]), float(m["sum_max_q"])) for m in trainer.metrics]
        rows.append(summary_row(s, run=name, actions=RUN_ACTIONS[name], gamma=gammas[name],
                                train_self_loop_share=summary["self_loop_share"],
                                eval_self_loop_share=res.self_loop_share(), train_steps=summary["steps"],
                                train_updates=summary["updates"], lem_shifts=len(summary["shifts"]),
                                final_sum_max_q=summary["sum_max_q"]))
    files = []
    if out:
        os.makedirs(out, exist_ok=True)
        write_csv(os.path.join(out, "deviation.csv"), rows)
        write_csv(os.path.join(out, "deviation_curves.csv"),
                  [{"run": n, "step": st, "sum_max_q": v} for n in RUNS for st, v in curves[n]])
        _plot(os.path.join(out, "deviation.png"), rows, curves, k, gamma_p, episodes, seed)
        files = [os.path.join(out, f) for f in ("deviation.csv", "deviation_curves.csv", "deviation.png")]
    return {"rows": rows, "curves": curves, "summaries": summaries, "k": k, "gamma_p": gamma_p, "files": files}


def rows_text(rows: list[dict]) -> str:
    """A fixed-width table of the three runs."""
    head = ["run", "gamma", "success", "95% CI", "actions", "time steps", "s'==s (train)", "s'==s (eval)",
            "LEM shifts"]
    lines = [[r["run"], f"{r['gamma']:.4f}", fmt_pct(r["success"]),
              f"{fmt_pct(r['ci95_lo'])}-{fmt_pct(r['ci95_hi'])}", fmt_num(r["mean_steps"]),
              fmt_num(r["mean_time_steps"]), fmt_pct(r["train_self_loop_share"]), fmt_pct(r["eval_self_loop_share"]),
              str(r["lem_shifts"])] for r in rows]
    widths = [max(len(h), *(len(c[i]) for c in lines)) for i, h in enumerate(head)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join([fmt.format(*head), fmt.format(*("-" * w for w in widths))] + [fmt.format(*c) for c in lines])


def _diff(a: float, b: float) -> str:
    if math.isnan(a) or math.isnan(b):
        return "cannot be compared"
    return f"{100 * (a - b):+.1f} points"


def comparison_text(res: dict) -> str:
    """One paragraph: what each comparison shows, read from the figures."""
    r = {row["run"]: row for row in res["rows"]}
    sc, p, pm = r["state-change"], r["primitive"], r["primitive-matched-gamma"]
    return (
        f"Self-loops: with one-primitive actions {fmt_pct(p['train_self_loop_share'])} of training's updates leave "
        f"the state unchanged, against {fmt_pct(sc['train_self_loop_share'])} with state-change actions (paper 4.2: "
        f"most one-primitive transitions are self-loops). Same gamma per primitive (primitive vs state-change): success "
        f"{fmt_pct(p['success'])} vs {fmt_pct(sc['success'])} ({_diff(p['success'], sc['success'])}); with 0.8 per "
        f"33 ms the goal reward is discounted away over the k = {res['k']:.2f} primitives a state change takes, so "
        f"this mixes the deviation problem with a far shorter horizon. Matched gamma (gamma_p = 0.8^(1/k) = "
        f"{res['gamma_p']:.4f}, the same discount per state change): success {fmt_pct(pm['success'])} vs "
        f"{fmt_pct(sc['success'])} ({_diff(pm['success'], sc['success'])}); what remains is the deviation problem "
        f"itself (self-loop updates with their variance, k times more updates per step, LEM checks k times as "
        f"often). Matched vs same gamma: {_diff(pm['success'], p['success'])}, the part due to the horizon alone.")


def _plot(path, rows, curves, k, gamma_p, episodes, seed):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(14, 4.2))
    names = [r["run"] for r in rows]
    x = range(len(rows))
    succ = [100 * r["success"] for r in rows]
    err = [[100 * (r["success"] - r["ci95_lo"]) for r in rows], [100 * (r["ci95_hi"] - r["success"]) for r in rows]]
    a1.bar(x, succ, yerr=err, capsize=4, color=["k", "0.5", "0.75"])
    a1.set_xticks(list(x), names, fontsize=8)
    a1.set_ylabel("success rate (%), 95% CI")
    for i, r in enumerate(rows):
        a1.text(i, 2, f"{fmt_num(r['mean_steps'])} actions\n{fmt_num(r['mean_time_steps'])} steps", ha="center",
                fontsize=7, color="w" if i == 0 else "k")
    w = 0.38
    a2.bar([i - w / 2 for i in x], [100 * r["train_self_loop_share"] for r in rows], w, color="k",
           label="training's updates")
    a2.bar([i + w / 2 for i in x], [100 * r["eval_self_loop_share"] for r in rows], w, color="0.6",
           label="evaluation's actions")
    a2.set_xticks(list(x), names, fontsize=8)
    a2.set_ylabel("actions with s' == s (%)")
    a2.legend(fontsize=8)
    for name, style, color in zip(names, ("-", "--", ":"), ("k", "0.4", "0.4")):
        c = curves[name]
        if c:
            a3.plot([s / 1e6 for s, _ in c], [v for _, v in c], linestyle=style, color=color, label=name)
    a3.set_xlabel("time steps (M, 33 ms primitives over all fields)")
    a3.set_ylabel("sum of max Q over S1+S2+S3")
    a3.legend(fontsize=8)
    fig.suptitle(f"State-action deviation (paper 4.2, Fig 3): k = {k:.2f} primitives per state change, "
                 f"gamma_p = {gamma_p:.4f}; {episodes} 'paper' starts, seed {seed}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
