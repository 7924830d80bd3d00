"""The experiment's plot with 95% CI bands over seeds (matplotlib, Agg)."""
from __future__ import annotations

import json
import math
import os

import numpy as np

from core.experiments.sweep.registry import PARAM_PREFIX, get_experiment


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
