"""Sweeps: one experiment over seeds x a parameter grid, each point one independent task.

A *task* is ``(experiment, seed, params)``. Its result is a flat dict of numbers from
the experiment's adapter: a few lines, registered with ``@experiment``, that call the
same core function as the single command (``gridworld.search_time``, the runs of
``run_figure``, ``experiments_eval.table2`` ...) with generators built from the seed,
so the seed alone fixes the result whichever engine or worker runs it.

Top to bottom:

* the experiments: ``EXPERIMENTS`` (name -> adapter, defaults, plot kind);
* ``Task`` and ``tasks_for``: the cartesian grid of parameter values times the seeds;
  a task's id hashes its experiment, seed and *resolved* parameters (adapter defaults
  filled in), so the same task always has the same id;
* ``run_task``: runs one task in whatever process it lands in and never raises: a
  crash becomes a row with ``status=error`` and the error text;
* ``TaskStore``: the sweep's CSV, one row per finished task, appended and fsynced row
  by row, so a sweep killed at any moment keeps every row it finished; a torn last
  line is dropped on reopening. Rerunning skips the tasks whose row says ``ok``;
* ``aggregate``: mean, Student-t 95% confidence interval, std and median of every
  result over the seeds of each parameter point;
* ``run_sweep``: ties them to an engine of ``core.engines``;
* ``plot_sweep``: the experiment's plot with CI bands (matplotlib, Agg).
"""
from __future__ import annotations

import csv
import functools
import hashlib
import io
import itertools
import json
import math
import os
import socket
import subprocess
import time
import traceback
from dataclasses import dataclass, field
from datetime import datetime, timezone
from typing import Callable

import numpy as np

from .qlearning import fsync_folder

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
    from . import gridworld as gw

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
        lin, ex, pw = gw.fit_linear(ks, ys), gw.fit_exponential(ks, ys), gw.fit_power(ks, ys)
        out[f"{method}_exp_base"] = ex["base"] if ex else math.nan
        out[f"{method}_exp_r2"] = ex["r2"] if ex else math.nan
        out[f"{method}_lin_r2"] = lin["r2"] if lin else math.nan
        out[f"{method}_power_exponent"] = pw["exponent"] if pw else math.nan
        out[f"{method}_power_r2"] = pw["r2"] if pw else math.nan
    return out


def _train_defaults() -> dict:
    from .params import LearningParams

    return dict(steps=12_000_000, fields=512, curve_points=10, alpha=LearningParams.alpha,
                gamma=LearningParams.gamma, dt=LearningParams.dt, mapper="geometric", noise="none",
                delay_frames=0, explore_epsilon=1.0)


def _figure_task(figure: str, seed: int, steps: int, fields: int, curve_points: int, **train) -> dict:
    """Every curve of ``run_figure(figure)`` (same runs, same TrainConfig, one process),
    with sum max Q over S1+S2+S3 read at ``curve_points`` evenly spaced step counts
    (``<run>/curve_01`` .. at steps * i / curve_points)."""
    from dataclasses import replace

    from .experiments_learning import runs_for
    from .lem import ALL_SEEN
    from .training import TrainConfig, Trainer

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
# seed (one process), then the function of core.experiments_eval evaluates it with the
# same seed -- what `lemsoccer experiment NAME --seed S --steps N` does.
_EVAL_FIELDS = ("success", "ci95_lo", "ci95_hi", "mean_steps", "mean_time_steps", "goals", "outs", "timeouts",
                "episodes", "paper_success", "paper_steps", "paper_success_a", "paper_success_b")


def _eval_module():
    try:
        from . import experiments_eval
    except ImportError as exc:
        raise RuntimeError(f"this experiment is not available yet: core/experiments_eval.py ({exc})") from None
    return experiments_eval


def _eval_defaults(**extra) -> dict:
    from .params import LearningParams

    defaults = dict(steps=12_000_000, fields=2048, alpha=LearningParams.alpha, gamma=LearningParams.gamma,
                    dt=LearningParams.dt, episodes=1000, starts="paper")
    defaults.update(extra)
    return defaults


def _policy(X, seed: int, steps: int, fields: int, **train):
    q, summary = X.train_policy(steps, seed, None, fields=fields, workers=1, **train)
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
    X = _eval_module()
    q, out = _policy(X, seed, steps, fields, **train)
    res = X.table2(q=q, episodes=episodes, seed=seed, starts=starts)
    return {**_flatten(res["rows"], lambda r: r["controller"]), **out}


@experiment("delay", "7b-2: learned policy with 0 and FRAMES frames of sensor delay (trained without/with it)",
            plot="success", **_eval_defaults(frames=2, train_delayed=True))
def delay_task(seed, steps, fields, episodes, starts, frames, train_delayed, **train) -> dict:
    X = _eval_module()
    q, out = _policy(X, seed, steps, fields, **train)
    q_delayed = None
    if train_delayed:
        q_delayed, _ = _policy(X, seed, steps, fields, delay_frames=frames, **train)
    res = X.delay(q=q, q_delayed=q_delayed, episodes=episodes, seed=seed, starts=starts, frames=frames,
                  train_delayed=train_delayed)
    return {**_flatten(res["rows"], lambda r: f"trained{r['trained_delay']}_eval{r['eval_delay']}"), **out}


@experiment("sim2real", "6.2: policy trained on exact projections, evaluated through the rendered image (+ noise)",
            plot="success", **_eval_defaults(episodes=500))
def sim2real_task(seed, steps, fields, episodes, starts, **train) -> dict:
    X = _eval_module()
    q, out = _policy(X, seed, steps, fields, **train)
    res = X.sim2real(q=q, episodes=episodes, seed=seed, starts=starts)
    return {**_flatten(res["rows"], lambda r: f"{r['mapper']}_{r['noise']}"), **out}


@experiment("gamma", "Fig 7 b/c: a policy trained with discount factor GAMMA, success and steps (sweep gamma)",
            plot="gamma", **_eval_defaults())
def gamma_task(seed, steps, fields, episodes, starts, gamma, **train) -> dict:
    X = _eval_module()
    q, out = _policy(X, seed, steps, fields, gamma=gamma, **train)
    res = X.gamma((gamma,), episodes=episodes, seed=seed, starts=starts, qtables={gamma: q})
    return {**_flatten(res["rows"], lambda r: "policy"), **out}


# ------------------------------------------------------------------ tasks
@dataclass(frozen=True)
class Task:
    experiment: str
    seed: int
    params: tuple  # sorted (name, value) pairs, adapter defaults included

    @property
    def config(self) -> dict:
        return dict(self.params)

    @property
    def task_id(self) -> str:
        key = json.dumps([self.experiment, int(self.seed), sorted(self.params)], sort_keys=True)
        return hashlib.sha1(key.encode()).hexdigest()[:16]


def parse_seeds(text: str) -> list[int]:
    """``"0..9"`` (inclusive), ``"0,3,7"`` or a mix such as ``"0..4,10"``."""
    seeds: list[int] = []
    for item in str(text).split(","):
        item = item.strip()
        if not item:
            continue
        try:
            if ".." in item:
                lo, hi = (int(x) for x in item.split("..", 1))
                if hi < lo:
                    raise ValueError
                seeds.extend(range(lo, hi + 1))
            else:
                seeds.append(int(item))
        except ValueError:
            raise ValueError(f"seeds must look like 0..99 or 0,1,5, got {text!r}") from None
    if not seeds:
        raise ValueError("no seeds given")
    if min(seeds) < 0:
        raise ValueError("seeds must be non-negative")
    return list(dict.fromkeys(seeds))


def parse_param(text: str) -> tuple[str, list[str]]:
    """``"alpha=0.1,0.25"`` -> ``("alpha", ["0.1", "0.25"])``."""
    name, sep, values = str(text).partition("=")
    name = name.strip()
    vals = [v.strip() for v in values.split(",") if v.strip()]
    if not sep or not name or not vals:
        raise ValueError(f"--param must look like name=v1,v2, got {text!r}")
    return name, vals


def _coerce(name: str, value, default):
    """A grid value as the type of the adapter's default (so 1 and 1.0 are one task)."""
    try:
        if isinstance(default, bool):
            if str(value).lower() in ("1", "true", "yes"):
                return True
            if str(value).lower() in ("0", "false", "no"):
                return False
            raise ValueError
        if isinstance(default, int):
            f = float(value)
            if not f.is_integer():
                raise ValueError
            return int(f)
        if isinstance(default, float):
            return float(value)
    except ValueError:
        raise ValueError(f"parameter {name}: {value!r} is not a {type(default).__name__}") from None
    if default is None:  # optional numeric settings, e.g. stop_after
        if str(value).lower() == "none":
            return None
        try:
            f = float(value)
            return int(f) if f.is_integer() else f
        except ValueError:
            return str(value)
    return str(value)


def resolve_grid(experiment: str, grid: dict) -> list[dict]:
    """Every point of the grid, each with the adapter's defaults filled in."""
    exp = get_experiment(experiment)
    unknown = sorted(set(grid) - set(exp.defaults))
    if unknown:
        raise ValueError(f"{experiment} has no parameter {', '.join(unknown)}; "
                         f"it takes {', '.join(sorted(exp.defaults))}")
    names = list(grid)
    typed = [[_coerce(n, v, exp.defaults[n]) for v in grid[n]] for n in names]
    points = []
    for combo in itertools.product(*typed):
        point = dict(exp.defaults)
        point.update(zip(names, combo))
        points.append(point)
    return points


def tasks_for(experiment: str, seeds, grid: dict | None = None) -> list[Task]:
    """Tasks in point-major order: all seeds of the first point, then the next."""
    out = []
    for point in resolve_grid(experiment, dict(grid or {})):
        for seed in seeds:
            out.append(Task(experiment, int(seed), tuple(sorted(point.items()))))
    return out


# ------------------------------------------------------------------ one task
def run_task(task: Task) -> dict:
    """Run one task here; never raises. Returns its row (results are numbers)."""
    t0 = time.perf_counter()
    row = {"task_id": task.task_id, "experiment": task.experiment, "seed": task.seed,
           "config": json.dumps(task.config, sort_keys=True), "host": socket.gethostname()}
    try:
        results = get_experiment(task.experiment).run(task.seed, **task.config)
        bad = [k for k in results if k in BASE_COLUMNS or k.startswith(PARAM_PREFIX)]
        if bad:
            raise RuntimeError(f"adapter result names clash with sweep columns: {bad}")
        row.update({k: _number(v) for k, v in results.items()})
        row.update(status="ok", error="")
    except BaseException as exc:  # noqa: BLE001 - a crash is a result of the sweep, not its end
        if isinstance(exc, KeyboardInterrupt):
            raise
        last = traceback.extract_tb(exc.__traceback__)[-1:] or [None]
        where = f" at {os.path.basename(last[0].filename)}:{last[0].lineno}" if last[0] else ""
        row.update(status="error", error=one_line(f"{type(exc).__name__}: {exc}{where}"))
    row["wall_s"] = round(time.perf_counter() - t0, 4)
    row["finished_utc"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
    return row


def _number(v):
    if isinstance(v, (bool, np.bool_)):
        return int(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if v is None:
        return float("nan")
    return float(v)


def one_line(text: str, limit: int = 500) -> str:
    text = " | ".join(s.strip() for s in str(text).splitlines() if s.strip())
    return text if len(text) <= limit else text[: limit - 3] + "..."


@functools.lru_cache(maxsize=1)
def provenance() -> dict:
    """Package version and git commit (``+dirty`` with uncommitted changes), once per sweep."""
    from importlib import metadata

    try:
        version = metadata.version("lem-soccer")
    except metadata.PackageNotFoundError:
        version = "unknown"
    here = os.path.dirname(os.path.abspath(__file__))
    commit = ""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                                timeout=10).stdout.strip()
        if commit:
            dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                                   capture_output=True, text=True, timeout=10).stdout.strip()
            commit += "+dirty" if dirty else ""
    except (OSError, subprocess.SubprocessError):
        commit = ""
    return {"package_version": version, "git_commit": commit}


# ------------------------------------------------------------------ the store
class TaskStore:
    """The sweep's CSV. Only the driving process writes it; each row is one line,
    appended, flushed and fsynced. A row with a column the header lacks rewrites the
    file (to a temporary file, fsynced, renamed over the old one)."""

    def __init__(self, path: str):
        self.path = path
        self.header: list[str] = []
        self.rows: list[dict] = []
        self._load()

    def _load(self) -> None:
        if not os.path.exists(self.path):
            return
        with open(self.path, "rb+") as fh:
            data = fh.read()
            if data and not data.endswith(b"\n"):  # killed while writing: drop the torn line
                fh.truncate(data.rfind(b"\n") + 1)
        with open(self.path, newline="") as fh:
            reader = csv.reader(fh)
            self.header = next(reader, [])
            for values in reader:
                if len(values) == len(self.header):
                    self.rows.append(dict(zip(self.header, values)))

    def done(self) -> set[str]:
        return {r["task_id"] for r in self.rows if r.get("status") == "ok"}

    def latest(self) -> dict[str, dict]:
        """task id -> its row; an ok row wins over a later error of the same task."""
        out: dict[str, dict] = {}
        for r in self.rows:
            old = out.get(r["task_id"])
            if old is None or r.get("status") == "ok" or old.get("status") != "ok":
                out[r["task_id"]] = r
        return out

    def append(self, row: dict) -> None:
        row = {k: _cell(v) for k, v in row.items()}
        new = [k for k in row if k not in self.header]
        self.rows.append(row)
        if new or not os.path.exists(self.path):
            self.header = _ordered_header(self.header + new)
            self._rewrite()
            return
        with open(self.path, "a", newline="") as fh:
            csv.writer(fh, lineterminator="\n").writerow([row.get(k, "") for k in self.header])
            fh.flush()
            os.fsync(fh.fileno())

    def _rewrite(self) -> None:
        folder = os.path.dirname(os.path.abspath(self.path))
        os.makedirs(folder, exist_ok=True)
        tmp = self.path + ".tmp"
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(self.header)
            for r in self.rows:
                w.writerow([r.get(k, "") for k in self.header])
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.path)
        fsync_folder(folder)


def _cell(v) -> str:
    if isinstance(v, float):
        return repr(v)  # round-trips exactly: same numbers on every engine compare equal as text
    return one_line(v) if isinstance(v, str) else str(v)


def _ordered_header(cols: list[str]) -> list[str]:
    base = [c for c in BASE_COLUMNS if c in cols] + [c for c in BASE_COLUMNS if c not in cols]
    params = sorted(c for c in cols if c.startswith(PARAM_PREFIX))
    rest = [c for c in cols if c not in BASE_COLUMNS and not c.startswith(PARAM_PREFIX)]
    return ["task_id", "experiment", "seed"] + params + [c for c in base if c not in ("task_id", "experiment", "seed")] + rest




def atomic_write_text(path: str, text: str) -> None:
    tmp = path + ".tmp"
    with open(tmp, "w", newline="") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


# ------------------------------------------------------------------ statistics
def _betacf(a: float, b: float, x: float) -> float:
    """Continued fraction of the incomplete beta function (modified Lentz)."""
    tiny, qab, qap, qam = 1e-300, a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 500):
        m2 = 2 * m
        for num in (m * (b - m) * x / ((qam + m2) * (a + m2)), -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))):
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + num / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < 1e-15:
            break
    return h


def _betainc(a: float, b: float, x: float) -> float:
    """Regularised incomplete beta I_x(a, b)."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    lbt = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(lbt) * _betacf(a, b, x) / a
    return 1.0 - math.exp(lbt) * _betacf(b, a, 1.0 - x) / b


def t_cdf(t: float, df: float) -> float:
    """Student's t distribution function."""
    tail = 0.5 * _betainc(df / 2.0, 0.5, df / (df + t * t))
    return 1.0 - tail if t > 0 else tail


@functools.lru_cache(maxsize=256)
def t_quantile(p: float, df: int) -> float:
    """Quantile of Student's t (bisection on ``t_cdf``), e.g. t(0.975, 9) = 2.262."""
    if not 0.5 <= p < 1.0:
        raise ValueError("p must be in [0.5, 1)")
    lo, hi = 0.0, 1.0
    while t_cdf(hi, df) < p:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-12 * max(1.0, hi):
            break
    return 0.5 * (lo + hi)


def mean_ci(values, level: float = CI_LEVEL) -> dict:
    """Mean with the t-based confidence interval, std and median over the finite values."""
    x = np.asarray([v for v in values if v is not None], dtype=float)
    x = x[np.isfinite(x)]
    n = len(x)
    if n == 0:
        return {"n": 0, "mean": math.nan, "ci95_low": math.nan, "ci95_high": math.nan, "std": math.nan,
                "median": math.nan}
    mean = float(x.mean())
    std = float(x.std(ddof=1)) if n > 1 else math.nan
    half = t_quantile(0.5 + level / 2.0, n - 1) * std / math.sqrt(n) if n > 1 else math.nan
    return {"n": n, "mean": mean, "ci95_low": mean - half, "ci95_high": mean + half, "std": std,
            "median": float(np.median(x))}


def result_columns(rows: list[dict]) -> list[str]:
    cols: dict[str, None] = {}
    for r in rows:
        for k in r:
            if k not in BASE_COLUMNS and not k.startswith(PARAM_PREFIX):
                cols[k] = None
    return list(cols)


def aggregate(rows: list[dict], swept: list[str]) -> list[dict]:
    """One record per (parameter point, result): the point's swept values, ``metric``,
    ``n`` (finite values), ``mean``, ``ci95_low``, ``ci95_high``, ``std``, ``median``."""
    ok = [r for r in rows if r.get("status") == "ok"]
    by_point: dict[str, list[dict]] = {}
    for r in ok:
        by_point.setdefault(r["config"], []).append(r)
    out = []
    for config, group in by_point.items():
        point = json.loads(config)
        head = {name: point.get(name[len(PARAM_PREFIX):]) for name in swept}
        for metric in result_columns(group):
            vals = [_float(r.get(metric)) for r in group]
            out.append({**head, "metric": metric, "seeds": len(group), **mean_ci(vals), "config": config})
    return out


def _float(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def write_aggregate(path: str, records: list[dict], swept: list[str]) -> None:
    cols = swept + ["metric", "seeds", "n", "mean", "ci95_low", "ci95_high", "std", "median", "config"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for rec in records:
        w.writerow([_cell(rec.get(c, "")) for c in cols])
    atomic_write_text(path, buf.getvalue())


# ------------------------------------------------------------------ the sweep
@dataclass
class SweepReport:
    experiment: str
    out: str
    tasks: int
    skipped: int = 0
    ran: int = 0
    failed: list[dict] = field(default_factory=list)
    seconds: float = 0.0
    csv_path: str = ""
    aggregate_path: str = ""
    plots: list[str] = field(default_factory=list)
    aggregate: list[dict] = field(default_factory=list)


def tasks_csv(out: str, experiment: str) -> str:
    return os.path.join(out, f"{experiment}_tasks.csv")


def run_sweep(experiment: str, seeds, grid: dict | None = None, out: str = "runs/sweep", engine: str = "local",
              workers: int | None = None, address: str | None = None, progress=None, plots: bool = True,
              log=None) -> SweepReport:
    """Run the tasks of ``experiment`` x ``seeds`` x ``grid`` not yet done in ``out``.

    ``progress(done, total, failed)`` is called after every finished task; ``log(text)``
    gets one line per failed task. Writes ``<experiment>_tasks.csv`` (one row per
    task), ``<experiment>_aggregate.csv`` and the CI-band plots into ``out``.
    """
    from .engines import run_tasks

    grid = dict(grid or {})
    tasks = tasks_for(experiment, seeds, grid)
    os.makedirs(out, exist_ok=True)
    store = TaskStore(tasks_csv(out, experiment))
    done = store.done()
    todo = [t for t in tasks if t.task_id not in done]
    report = SweepReport(experiment, out, len(tasks), skipped=len(tasks) - len(todo), csv_path=store.path)
    stamp = {**provenance(), "engine": engine}
    swept = [PARAM_PREFIX + name for name in grid]
    t0 = time.perf_counter()
    finished = report.skipped
    if progress:
        progress(finished, len(tasks), 0)

    def on_result(task: Task, row: dict) -> None:
        nonlocal finished
        row = {**row, **stamp}
        for name in grid:
            row[PARAM_PREFIX + name] = task.config[name]
        store.append(row)
        finished += 1
        report.ran += 1
        if row.get("status") != "ok":
            report.failed.append(row)
            if log:
                log(f"task {task.task_id} (seed {task.seed}, {_point_label(task.config, grid)}) failed: "
                    f"{row.get('error')}")
        if progress:
            progress(finished, len(tasks), len(report.failed))

    if todo:
        run_tasks(todo, on_result, engine=engine, workers=workers, address=address)
    report.seconds = time.perf_counter() - t0
    wanted = {t.task_id for t in tasks}
    rows = [r for tid, r in store.latest().items() if tid in wanted]
    report.aggregate = aggregate(rows, swept)
    report.aggregate_path = os.path.join(out, f"{experiment}_aggregate.csv")
    write_aggregate(report.aggregate_path, report.aggregate, swept)
    if plots and report.aggregate:
        report.plots = plot_sweep(experiment, report.aggregate, swept, out)
    return report


def _point_label(config: dict, grid: dict) -> str:
    return " ".join(f"{k}={config[k]}" for k in grid) or "defaults"


# ------------------------------------------------------------------ CI-band plots
def _points(records: list[dict], swept: list[str]) -> list[tuple[str, dict]]:
    """(label, {metric: record}) per parameter point, in first-seen order."""
    groups: dict[tuple, dict] = {}
    for rec in records:
        key = tuple(rec.get(c) for c in swept)
        groups.setdefault(key, {})[rec["metric"]] = rec
    return [(" ".join(f"{c[len(PARAM_PREFIX):]}={v}" for c, v in zip(swept, key)) or "defaults", metrics)
            for key, metrics in groups.items()]


def plot_sweep(experiment: str, records: list[dict], swept: list[str], out: str) -> list[str]:
    """The single experiment's plot with a 95% CI band (mean over seeds), one panel per
    parameter point, into ``out/<experiment>_ci.png``. Returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kind = get_experiment(experiment).plot
    path = os.path.join(out, f"{experiment}_ci.png")
    if kind == "gamma":
        fig, ax = plt.subplots(figsize=(6, 4.2))
        _draw_gamma(ax, records)
        ax.set_title(f"{experiment}: mean over seeds and 95% CI", fontsize=9)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return [path]
    points = _points(records, swept)
    cols = min(3, len(points))
    rows = -(-len(points) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.5 * cols, 4.2 * rows), squeeze=False)
    draw = {"fig6": _draw_fig6, "curves": _draw_curves, "success": _draw_success}.get(kind, _draw_bars)
    for ax, (label, metrics) in zip(axes.flat, points):
        draw(ax, metrics)
        seeds = max((m["seeds"] for m in metrics.values()), default=0)
        ax.set_title(f"{experiment}, {label}, {seeds} seeds, mean and 95% CI", fontsize=9)
    for ax in list(axes.flat)[len(points):]:
        ax.set_visible(False)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


def _band(ax, xs, recs, label, style="-", log=False, color=None):
    mean = np.array([r["mean"] for r in recs], dtype=float)
    lo = np.array([r["ci95_low"] for r in recs], dtype=float)
    hi = np.array([r["ci95_high"] for r in recs], dtype=float)
    lo = np.where(np.isfinite(lo), lo, mean)
    hi = np.where(np.isfinite(hi), hi, mean)
    if log:  # a t interval can reach below zero; a log axis shows it from the smallest mean
        lo = np.maximum(lo, np.nanmin(mean[mean > 0]) / 10 if np.any(mean > 0) else 1e-9)
    line, = ax.plot(xs, mean, style, marker="o", ms=3, label=label, color=color)
    ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.2, lw=0)


def _draw_fig6(ax, metrics: dict) -> None:
    styles = {"lem": "-", "fixed": "--", "random": ":"}
    labels = {"lem": "with LEM", "fixed": "without LEM, fixed start", "random": "without LEM, random start"}
    for method, style in styles.items():
        keys = sorted((int(m.rsplit("_k", 1)[1]), m) for m in metrics if m.startswith(f"{method}_steps_k"))
        if keys:
            _band(ax, [k for k, _ in keys], [metrics[m] for _, m in keys], labels[method], style, log=True)
    ax.set_yscale("log")
    ax.set_xlabel("maximum distance to the goal k = 2(n-1)")
    ax.set_ylabel("search time (steps)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)


def _draw_curves(ax, metrics: dict) -> None:
    styles = {"lem": "-", "no-lem": "--", "lem-S1-only": ":", "lem-S1+S2": "-."}
    runs = list(dict.fromkeys(m.split("/", 1)[0] for m in metrics if "/curve_" in m))
    for run in runs:
        keys = sorted(m for m in metrics if m.startswith(f"{run}/curve_"))
        steps = json.loads(metrics[keys[0]]["config"])["steps"]
        xs = [steps * (i + 1) // len(keys) / 1e6 for i in range(len(keys))]
        _band(ax, xs, [metrics[m] for m in keys], f"sum max Q, {run}", styles.get(run, "-"))
    ax.set_xlabel("time step (M primitives of 33 ms)")
    ax.set_ylabel("sum of max Q over S1+S2+S3")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)


def _draw_bars(ax, metrics: dict) -> None:
    names = [m for m in metrics if np.isfinite(metrics[m]["mean"])]
    mean = np.array([metrics[m]["mean"] for m in names])
    err = np.array([[metrics[m]["mean"] - metrics[m]["ci95_low"], metrics[m]["ci95_high"] - metrics[m]["mean"]]
                    for m in names]).T if names else None
    ax.barh(range(len(names)), mean, xerr=np.nan_to_num(err) if names else None, color="0.7", capsize=3)
    ax.set_yticks(range(len(names)), names, fontsize=7)
    ax.invert_yaxis()
    ax.grid(True, axis="x", alpha=0.3)


def _draw_success(ax, metrics: dict) -> None:
    """Success rate per condition (mean over seeds, 95% CI), the paper's figure in red."""
    names = [m[: -len("/success")] for m in metrics if m.endswith("/success")]
    mean = np.array([metrics[f"{c}/success"]["mean"] for c in names]) * 100
    lo = np.array([metrics[f"{c}/success"]["ci95_low"] for c in names]) * 100
    hi = np.array([metrics[f"{c}/success"]["ci95_high"] for c in names]) * 100
    x = np.arange(len(names))
    ax.bar(x, mean, color="0.7", label="ours: mean over seeds")
    ax.errorbar(x, mean, yerr=np.nan_to_num([mean - lo, hi - mean]), fmt="none", color="k", capsize=3,
                label="95% CI (t, over seeds)")
    for key, style in (("paper_success", "r_"), ("paper_success_a", "r_"), ("paper_success_b", "b_")):
        paper = [metrics.get(f"{c}/{key}", {}).get("mean", math.nan) * 100 for c in names]
        if np.isfinite(paper).any():
            ax.plot(x, paper, style, ms=18, mew=3, label=key.replace("_", " "))
    ax.set_xticks(x, names, fontsize=7, rotation=20)
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=7)


def _draw_gamma(ax, records: list[dict]) -> None:
    """Success and mean primitives to the goal against the discount factor."""
    by = {m: sorted(((json.loads(r["config"])["gamma"], r) for r in records if r["metric"] == m),
                    key=lambda t: t[0]) for m in ("policy/success", "policy/mean_time_steps")}
    pts = by["policy/success"]
    if pts:
        _band(ax, [g for g, _ in pts], [{k: 100 * r[k] for k in ("mean", "ci95_low", "ci95_high")} for _, r in pts],
              "success rate (%)")
    ax.set_xlabel("discount factor gamma")
    ax.set_ylabel("success rate (%)")
    ax.legend(loc="upper left", fontsize=8)
    steps = by["policy/mean_time_steps"]
    if steps:
        ax2 = ax.twinx()
        _band(ax2, [g for g, _ in steps], [r for _, r in steps], "mean steps to the goal (33 ms)", "--", color="C1")
        ax2.set_ylabel("mean steps to the goal")
        ax2.legend(loc="upper right", fontsize=8)
