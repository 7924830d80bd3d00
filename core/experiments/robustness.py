"""The learned policy under the real robot's conditions, judged by the evaluation protocol
(core/experiments/evaluate.py) beside the paper's figures:

* ``delay``: with 0 and 2 frames of sensor delay (7b-2), trained without and with it;
* ``sim2real``: trained with the geometric mapper, evaluated through the rendered image
  (vision mapper) with the paper's noise (6.2).
"""
from __future__ import annotations

import os

import numpy as np

from core.experiments.controllers import make_controller
from core.experiments.evaluate import evaluate
from core.experiments.policy import save_policy, train_policy
from core.experiments.rows import summary_row, write_csv
from core.params import Params
from core.sim.robot import ROBOTS

PAPER_DELAY = {0: 0.75, 2: 0.60}
PAPER_SIM2REAL = {"simulation": 0.785, "real robot": 0.60}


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
        save_policy(out, "qtable.npz", q, meta)
    policies[0] = q
    if q_delayed is None and train_delayed:
        q_delayed, meta = train_policy(steps, seed, progress, workers, delay_frames=frames)
        save_policy(out, f"qtable_delay{frames}.npz", q_delayed, meta)
    if q_delayed is not None:
        policies[frames] = q_delayed
    reading_a = {(0, frames): PAPER_DELAY[0], (frames, frames): PAPER_DELAY[2]}  # both on a delayed robot
    reading_b = {(0, 0): PAPER_DELAY[0], (0, frames): PAPER_DELAY[2]}           # one policy, with/without delay
    rows = []
    for trained, qq in policies.items():
        for ev in (0, frames):
            c = make_controller("learned", params, qtable=qq)
            s = evaluate(c, episodes=episodes, seed=seed, starts=starts, delay_frames=ev, params=params).summary()
            rows.append(summary_row(s, trained_delay=trained, eval_delay=ev,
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
    """Our success (95% CI) per row, with the paper's figures (``paper_keys``: legend -> row key)."""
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


ROBOT_LABELS = {"ideal": "simulation (ideal robot)", "image": "camera image only", "noise": "image noise only (lasting transmitter errors)",
                "delay": "2 frames of delay only", "eccentric-ball": "eccentric ball only", "wheels": "unequal wheels only",
                "real": "real robot (all of them)"}


def sim2real(q=None, episodes: int = 500, seed: int = 0, starts: str = "paper", steps: int | None = None,
             out: str | None = None, progress=None, workers: int = 1, controllers=("learned", "servo2")):
    """One policy trained on the ideal robot (as the paper's was, in simulation), evaluated on
    the ideal robot, on each real-robot effect alone, and on the real robot with all of them
    (``core.sim.robot``), beside the servo with two controllers on the same starts."""
    params = Params()
    if q is None:
        q, meta = train_policy(steps, seed, progress, workers)
        save_policy(out, "qtable.npz", q, meta)
    order = ["ideal", *[r for r in ROBOTS if r not in ("ideal", "real")], "real"]
    paper = {"ideal": PAPER_SIM2REAL["simulation"], "real": PAPER_SIM2REAL["real robot"]}
    rows = []
    for name in controllers:
        for robot in order:
            c = make_controller(name, params, qtable=q)
            s = evaluate(c, episodes=episodes, seed=seed, starts=starts, params=params, robot=robot).summary()
            rows.append(summary_row(s, controller=name, robot=robot, condition=ROBOT_LABELS[robot],
                                    paper_success=paper.get(robot, float("nan")) if name == "learned" else float("nan"),
                                    paper_note={"ideal": "Table 2 simulation", "real": "real robot, ~100 attempts"}.get(
                                        robot, "") if name == "learned" else ""))
    files = []
    if out:
        write_csv(os.path.join(out, "sim2real.csv"), rows)
        _plot_bars(os.path.join(out, "sim2real.png"), rows, [f"{r['controller']}\n{r['robot']}" for r in rows],
                   {"paper": "paper_success"}, f"Simulation to real (6.2, 7): {episodes} attempts, seed {seed}")
        files = [os.path.join(out, "sim2real.csv"), os.path.join(out, "sim2real.png")]
    return {"rows": rows, "files": files}
