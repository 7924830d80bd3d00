"""The sweep's experiments: ``EXPERIMENTS`` (name -> adapter, defaults, plot kind).

Each adapter is a few lines, registered with ``@experiment``, that call the same core
function as the single command (``gridworld.search_time``, the runs of ``run_figure``,
``table2.table2`` ...) with generators built from the seed, so the seed alone fixes the
result whichever engine or worker runs it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from core.experiments import fits
from core.experiments import gridworld as gw
from core.experiments.discount import gamma as gamma_experiment
from core.experiments.figures import PAPER_FIG8, runs_for
from core.experiments.policy import train_policy
from core.experiments.robustness import delay, sim2real
from core.experiments.table2 import table2
from core.learning.config import TrainConfig
from core.learning.lem import ALL_SEEN
from core.learning.training import Trainer
from core.params import LearningParams

BASE_COLUMNS = ["task_id", "experiment", "seed", "status", "error", "wall_s", "finished_utc", "host", "engine",
                "package_version", "git_commit", "config"]
PARAM_PREFIX = "param_"
CI_LEVEL = 0.95


# ------------------------------------------------------------------ the experiments
@dataclass(frozen=True)
class Experiment:
    name: str
    run: Callable[..., dict]
    "(seed, **params) -> flat dict of numbers; the seed alone fixes the result."
    defaults: dict
    "Every parameter the adapter takes, with its default: a sweep's grid overrides some."
    help: str
    plot: str = "bars"
    "CI-band plot: fig6 (steps vs k), curves (sum max Q vs steps), success (bars), gamma (vs gamma), bars."


EXPERIMENTS: dict[str, Experiment] = {}


def experiment(name: str, help: str, plot: str = "bars", **defaults):
    """Register an adapter under ``name`` (``lemsoccer sweep NAME``)."""
    def wrap(fn):
        EXPERIMENTS[name] = Experiment(name, fn, defaults, help, plot)
        return fn
    return wrap


def get_experiment(name: str) -> Experiment:
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; choose from {', '.join(EXPERIMENTS)}")
    return EXPERIMENTS[name]


@experiment("fig6", "Fig 6 grid world: search time vs depth k = 2(n-1), LEM / fixed start / random start",
            plot="fig6", n_min=2, n_max=6, max_steps=2_000_000, alpha=0.25, gamma=0.9, p_move=0.75,
            after_last="all", base_seed=0)
def fig6_task(seed, n_min, n_max, max_steps, alpha, gamma, p_move, after_last, base_seed) -> dict:
    """Run number ``seed`` of ``lemsoccer gridworld --seed base_seed``: the generator of
    ``run_fig6`` (``SeedSequence(base_seed, spawn_key=(n, method, seed))``), so sweep
    seeds 0..6 are exactly the 7 runs behind the single command's default medians.
    Besides steps and censoring per k, per-seed fits over the uncensored k: the growth
    base of an exponential fit, the exponent of a power law (diagnostic, not in the
    paper) and the R^2 of each."""

    if not 2 <= n_min <= n_max:
        raise ValueError(f"need 2 <= n_min <= n_max, got {n_min}, {n_max}")
    out = {}
    for mi, method in enumerate(gw.METHODS):
        ks, ys = [], []
        for n in range(n_min, n_max + 1):
            ss = np.random.SeedSequence(base_seed, spawn_key=(n, mi, seed))
            r = gw.search_time(n, method, np.random.Generator(np.random.PCG64(ss)), max_steps=max_steps,
                               alpha=alpha, gamma=gamma, p_move=p_move, after_last=after_last)
            k = gw.depth(n)
            out[f"{method}_steps_k{k}"] = r["steps"]
            out[f"{method}_censored_k{k}"] = r["censored"]
            if not r["censored"]:
                ks.append(k)
                ys.append(r["steps"])
        lin, ex, pw = fits.fit_linear(ks, ys), fits.fit_exponential(ks, ys), fits.fit_power(ks, ys)
        out[f"{method}_exp_base"] = ex["base"] if ex else math.nan
        out[f"{method}_exp_r2"] = ex["r2"] if ex else math.nan
        out[f"{method}_lin_r2"] = lin["r2"] if lin else math.nan
        out[f"{method}_power_exponent"] = pw["exponent"] if pw else math.nan
        out[f"{method}_power_r2"] = pw["r2"] if pw else math.nan
    return out


def _train_defaults() -> dict:

    return dict(steps=TrainConfig.steps, fields=TrainConfig.fields, curve_points=10, alpha=LearningParams.alpha,
                gamma=LearningParams.gamma, dt=LearningParams.dt, mapper="geometric", noise="none",
                delay_frames=0, explore_epsilon=1.0)


def _figure_task(figure: str, seed: int, steps: int, fields: int, curve_points: int, **train) -> dict:
    """Every curve of ``run_figure(figure)`` (same runs, same TrainConfig, one process),
    with sum max Q over S1+S2+S3 read at ``curve_points`` evenly spaced step counts
    (``<run>/curve_01`` .. at steps * i / curve_points)."""


    if curve_points < 1:
        raise ValueError("curve_points must be at least 1")
    base = TrainConfig(steps=steps, seed=seed, fields=fields, workers=1, **train)
    out = {}
    for name, overrides in runs_for(figure):
        trainer = Trainer(replace(base, **overrides).validate())
        for i in range(1, curve_points + 1):
            # run() stops at the first step past its target, so chunks to absolute
            # targets take the same steps as one run() to the budget
            trainer.run(steps=max(0, steps * i // curve_points - trainer.primitives))
            out[f"{name}/curve_{i:02d}"] = float(trainer.q.max(axis=1)[ALL_SEEN].sum())
        s = trainer.summary()
        out[f"{name}/sum_max_q"] = out[f"{name}/curve_{curve_points:02d}"]
        for j in range(1, trainer.curriculum.last_stage if trainer.curriculum.m else 1):
            shift = s["shifts"][j - 1]["step"] if j <= len(s["shifts"]) else math.nan
            out[f"{name}/shift{j}_step"] = shift
            if name == "lem" and figure == "fig8":  # the paper's arrows in Fig 8, about 1.5M and 4.7M
                out[f"{name}/paper_shift{j}_step"] = PAPER_FIG8["shifts_M"][j - 1] * 1e6
        out.update({f"{name}/{k}": s[k] for k in ("stage", "converged", "updates", "attempts", "goals",
                                                  "success_recent")})
    return out


@experiment("fig8", "Fig 8: LEM on goal size vs no LEM vs partial knowledge, sum max Q over S1+S2+S3",
            plot="curves", **_train_defaults())
def fig8_task(seed, **params) -> dict:
    return _figure_task("fig8", seed, **params)


@experiment("fig9", "Fig 9: LEM on ball position vs no LEM vs S1 only, sum max Q over S1+S2+S3",
            plot="curves", **_train_defaults())
def fig9_task(seed, **params) -> dict:
    return _figure_task("fig9", seed, **params)


# The evaluation experiments (paper 7a, 7b, 6.2, Fig 7): train a policy with the task's
# seed (one process), then the function of core.experiments.table2, .robustness or
# .discount evaluates it with the same seed -- what `lemsoccer experiment NAME --seed S
# --steps N` does.
_EVAL_FIELDS = ("success", "ci95_lo", "ci95_hi", "mean_steps", "mean_time_steps", "goals", "outs", "timeouts",
                "episodes", "paper_success", "paper_steps", "paper_success_a", "paper_success_b")


def _eval_defaults(**extra) -> dict:

    defaults = dict(steps=12_000_000, fields=2048, alpha=LearningParams.alpha, gamma=LearningParams.gamma,
                    dt=LearningParams.dt, episodes=1000, starts="paper")
    defaults.update(extra)
    return defaults


def _policy(seed: int, steps: int, fields: int, **train):
    q, summary = train_policy(steps, seed, None, fields=fields, workers=1, **train)
    return q, {f"train/{k}": summary[k] for k in ("sum_max_q", "stage", "converged", "goals", "attempts")}


def _flatten(rows: list[dict], key) -> dict:
    """Evaluation rows -> ``<condition>/<figure>`` numbers (paper figures included)."""
    out = {}
    for r in rows:
        prefix = key(r)
        out.update({f"{prefix}/{k}": r[k] for k in _EVAL_FIELDS if k in r})
    return out


@experiment("table2", "Table 2: servo (1 and 2 controllers), learned policy, fuzzy rules, random; success and steps",
            plot="success", **_eval_defaults())
def table2_task(seed, steps, fields, episodes, starts, **train) -> dict:
    q, out = _policy(seed, steps, fields, **train)
    res = table2(q=q, episodes=episodes, seed=seed, starts=starts)
    return {**_flatten(res["rows"], lambda r: r["controller"]), **out}


@experiment("delay", "7b-2: learned policy with 0 and FRAMES frames of sensor delay (trained without/with it)",
            plot="success", **_eval_defaults(frames=2, train_delayed=True))
def delay_task(seed, steps, fields, episodes, starts, frames, train_delayed, **train) -> dict:
    q, out = _policy(seed, steps, fields, **train)
    q_delayed = None
    if train_delayed:
        q_delayed, _ = _policy(seed, steps, fields, delay_frames=frames, **train)
    res = delay(q=q, q_delayed=q_delayed, episodes=episodes, seed=seed, starts=starts, frames=frames,
                train_delayed=train_delayed)
    return {**_flatten(res["rows"], lambda r: f"trained{r['trained_delay']}_eval{r['eval_delay']}"), **out}


@experiment("sim2real", "6.2, 7: policy trained on the ideal robot, evaluated on each real-robot effect and on the real robot",
            plot="success", **_eval_defaults(episodes=500))
def sim2real_task(seed, steps, fields, episodes, starts, **train) -> dict:
    q, out = _policy(seed, steps, fields, **train)
    res = sim2real(q=q, episodes=episodes, seed=seed, starts=starts)
    return {**_flatten(res["rows"], lambda r: f"{r['controller']}_{r['robot']}"), **out}


@experiment("gamma", "Fig 7 b/c: a policy trained with discount factor GAMMA, success and steps (sweep gamma)",
            plot="gamma", **_eval_defaults())
def gamma_task(seed, steps, fields, episodes, starts, gamma, **train) -> dict:
    q, out = _policy(seed, steps, fields, gamma=gamma, **train)
    res = gamma_experiment((gamma,), episodes=episodes, seed=seed, starts=starts, qtables={gamma: q})
    return {**_flatten(res["rows"], lambda r: "policy"), **out}
