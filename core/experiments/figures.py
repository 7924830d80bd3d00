"""Figures 8 and 9 of paper 6.1: the sum of max Q over S1+S2+S3 with and without LEM.

Each figure trains several policies on the same seed and step budget:

* Fig 8 (goal-size axis): LEM with all three sets, without LEM (starts anywhere), and
  partial knowledge: S1 only (``stop_after=1``) and S1+S2 (``stop_after=2``);
* Fig 9 (ball-position axis): LEM with both sets, without LEM, and S1 only.

The curve is ``sum_max_q``: the sum over the 243 states where ball and goal are seen of
max_a Q (the paper's S1+S2+S3), recorded every dt state-change steps.
"""
from __future__ import annotations

import csv
import os
from dataclasses import replace

from core.learning.config import TrainConfig
from core.learning.training import Trainer

PAPER_FIG8 = {"shifts_M": [1.5, 4.7], "claim": "LEM curve far above the no-LEM curve; partial knowledge in between"}
PAPER_FIG9 = {"shifts_M": [], "claim": "one shift; LEM above no-LEM; partial and full knowledge closer than in Fig 8"}


def runs_for(figure: str) -> list[tuple[str, dict]]:
    if figure == "fig8":
        return [("lem", dict(curriculum="lem-goal-size")),
                ("no-lem", dict(curriculum="none")),
                ("lem-S1-only", dict(curriculum="lem-goal-size", stop_after=1)),
                ("lem-S1+S2", dict(curriculum="lem-goal-size", stop_after=2))]
    if figure == "fig9":
        return [("lem", dict(curriculum="lem-ball-position")),
                ("no-lem", dict(curriculum="none")),
                ("lem-S1-only", dict(curriculum="lem-ball-position", stop_after=1))]
    raise ValueError(f"unknown figure {figure!r}")


def run_figure(figure: str, steps: int = 12_000_000, seed: int = 0, fields: int = 2048, alpha: float | None = None,
               out: str | None = None, progress=None, workers: int = 1) -> dict:
    """Train every curve of the figure; returns {name: {"metrics": [...], "summary": {...}}}."""
    base = TrainConfig(steps=steps, seed=seed, fields=fields, workers=workers)
    if alpha is not None:
        base = replace(base, alpha=alpha)
    results = {}
    for name, overrides in runs_for(figure):
        cfg = replace(base, **overrides).validate()
        trainer = Trainer(cfg)
        summary = trainer.run(progress=(lambda t, n=name: progress(n, t)) if progress else None)
        results[name] = {"metrics": trainer.metrics, "summary": summary}
    if out:
        write_csv(os.path.join(out, f"{figure}.csv"), results)
        plot(os.path.join(out, f"{figure}.png"), figure, results)
    return results


def write_csv(path: str, results: dict) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    cols = ["run", "step", "updates", "stage", "sum_max_q", "delta_q", "delta_q_all", "epsilon", "shifted",
            "success_recent"]
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for name, r in results.items():
            for m in r["metrics"]:
                w.writerow({"run": name, **m})


def plot(path: str, figure: str, results: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    styles = {"lem": "-", "no-lem": "--", "lem-S1-only": ":", "lem-S1+S2": "-."}
    for name, r in results.items():
        xs = [m["step"] / 1e6 for m in r["metrics"]]
        ys = [m["sum_max_q"] for m in r["metrics"]]
        ax.plot(xs, ys, styles.get(name, "-"), label=f"sum max Q, {name}")
    lem = results.get("lem")
    if lem:
        for j, sh in enumerate(lem["summary"]["shifts"]):
            x = sh["step"] / 1e6
            ax.annotate(f"S{sh['to_stage'] - 1}->S{sh['to_stage']} ({x:.2f}M)", xy=(x, 0),
                        xytext=(x, ax.get_ylim()[1] * (0.12 + 0.1 * j)), arrowprops={"arrowstyle": "->"}, ha="center")
        ax2 = ax.twinx()
        ax2.plot([m["step"] / 1e6 for m in lem["metrics"]], [m["delta_q_all"] for m in lem["metrics"]], "s",
                 ms=2, mfc="none", color="grey", alpha=0.5, label="delta Q (S1+S2+S3), lem")
        ax2.set_ylabel("delta Q")
        ax2.legend(loc="lower right")
    ax.set_xlabel("time step (M = 10^6 primitives of 33 ms)")
    ax.set_ylabel("sum of max Q over S1+S2+S3")
    axis = "goal size" if figure == "fig8" else "ball position"
    ax.set_title(f"{figure}: LEM on the {axis} axis (paper Fig {figure[-1]})")
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def table(figure: str, results: dict) -> str:
    paper = PAPER_FIG8 if figure == "fig8" else PAPER_FIG9
    lines = [f"{figure}: run | final sum max Q (S1+S2+S3) | shifts at (M steps) | paper",
             "---|---|---|---"]
    for name, r in results.items():
        s = r["summary"]
        final = r["metrics"][-1]["sum_max_q"] if r["metrics"] else float("nan")
        shifts = ", ".join(f"{x['step'] / 1e6:.2f}" for x in s["shifts"]) or "-"
        ref = (", ".join(str(v) for v in paper["shifts_M"]) or "-") if name == "lem" else ""
        lines.append(f"{name} | {final:.2f} | {shifts} | {ref}")
    lines.append(f"paper: {paper['claim']}")
    return "\n".join(lines)
