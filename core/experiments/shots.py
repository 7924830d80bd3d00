"""Table 1 of paper 6.2 as a rate: how the states are mapped along successful shots.

The paper's Table 1 is the state-action data of one successful real shot (both objects
in view in 29 of its 30 time steps): 20 of 30 time steps (67%) and 14 of 24 state steps
(58%) mapped fully correctly, 3 of each completely wrongly (10%, 12.5%); the text says
"about 60%" correct and "completely incorrect mappings occur at the ratio of 15%".

Here the learned greedy policy (``argmax q[state]`` when each action begins) runs from
the evaluation's ``paper`` starts (``core.experiments.evaluate.draw_starts``) through
``core.learning.runner.ActionRunner`` on up to ``fields`` fields of one ``World`` side by
side; a field whose attempt ended takes the next start. Beside the chosen mapper (with
its noise and delay) a ``GeometricMapper`` maps the same world at every primitive, its
lost-side memory reset and updated exactly as the observation mapper's: the true state.
Only successful attempts (ball into the goal) are counted, by
``core.experiments.table1.count_mappings``: per frame (each 33 ms primitive: the state
the robot perceived when it sent it, as Table 1's rows) and per state step (the frame
each action began in: the state the action was chosen on). Same seed and ``fields``, same
numbers (another ``fields`` tiles the fields differently in one pymunk space, which rounds
differently).
One successful shot comes back as a Table 1 style excerpt.
"""
from __future__ import annotations

import os

import numpy as np

from core.experiments.evaluate import draw_starts
from core.experiments.rows import fixed_width, fmt_pct, write_csv
from core.experiments.table1 import MAPPING_CLASSES, count_mappings, marked_labels
from core.files.atomic import atomic_write
from core.files.qtable import validate_qtable
from core.learning.runner import ActionRunner
from core.params import Params
from core.perception.factory import make_mapper
from core.perception.mapper import GeometricMapper
from core.sim.robot import robot_model
from core.sim.world import GOAL, World
from core.spaces import states as S
from core.spaces.actions import ACTION_LABELS

UNITS = ("per_frame", "per_state_step")
UNIT_LABELS = {"per_frame": "per frame (33 ms)", "per_state_step": "per state step"}
# Table 1 counted: (fully correct, partly correct, completely wrong) of its one shot
PAPER_TABLE1 = {"per_frame": (20, 7, 3), "per_state_step": (14, 7, 3)}
PAPER_TEXT = {"correct": 0.60, "wrong": 0.15}  # 6.2: "about 60%" correct, "15%" completely incorrect


def table1(q, episodes: int = 500, seed: int = 0, mapper: str = "geometric", noise="none", delay_frames: int = 0,
           params: Params | None = None, fields: int = 256, max_rows: int = 40, out: str | None = None,
           robot: str = "ideal") -> dict:
    """Mapping counts over the successful shots of the greedy policy of ``q`` from the
    first ``episodes`` 'paper' starts of ``seed``. Returns ``counts`` (per unit, counts in
    ``MAPPING_CLASSES`` order), ``shares`` (None without a success), ``frames``,
    ``state_steps``, ``attempts`` (successful attempts counted), ``episodes``,
    ``errors_per_frame``, ``both_seen`` (share of counted frames whose true state sees
    ball and goal), ``shot`` (one shot's rows and text), ``rows`` (the CSV rows) and
    ``files`` (``table1.csv``, ``table1_shot.txt`` in ``out``, if given)."""
    params = params or Params()
    q = validate_qtable(q)
    if episodes < 1:
        raise ValueError("episodes must be at least 1")
    if fields < 1 or max_rows < 1:
        raise ValueError("fields and max_rows must be at least 1")
    robot_xy, theta, ball = draw_starts(episodes, seed, "paper", params)
    n = min(int(fields), episodes)
    cap = params.actions.max_primitives_per_attempt
    model = robot_model(robot, params)
    world = World(n, params.field, model, np.random.default_rng([seed, 3]))
    runner = ActionRunner(world, make_mapper(mapper, n, params, noise, delay_frames, np.random.default_rng([seed, 2]),
                                             model),
                          params)
    truth = GeometricMapper(n, params.field, params.camera, params.states)
    true_state = np.zeros(n, dtype=np.int64)
    trace = {k: np.zeros((n, cap), dtype=np.int64) for k in ("state", "true", "action")}
    trace["begin"] = np.zeros((n, cap), dtype=bool)
    start_of = np.full(n, -1, dtype=np.int64)
    active = np.zeros(n, dtype=bool)
    totals = {u: np.zeros(3, dtype=np.int64) for u in UNITS}
    tally = {"attempts": 0, "errors": 0, "both_seen": 0, "next": 0}
    shot = None

    def place(idx):
        idx = idx[: max(0, episodes - tally["next"])]
        j = np.arange(tally["next"], tally["next"] + len(idx))
        tally["next"] += len(idx)
        if len(idx):
            runner.place(idx, robot_xy[j], theta[j], ball[j])
            true_state[idx] = truth.reset_and_map(world, idx)
            start_of[idx] = j
            active[idx] = True

    place(np.arange(n))
    while active.any():
        idle = np.flatnonzero(active & (runner.action < 0))
        runner.begin(idle, np.argmax(q[runner.state[idle]], axis=1))
        live = np.flatnonzero(active)
        t = runner.attempt_primitives[live]
        trace["state"][live, t] = runner.state[live]
        trace["true"][live, t] = true_state[live]
        trace["action"][live, t] = runner.action[live]
        trace["begin"][live, t] = False
        trace["begin"][idle, runner.attempt_primitives[idle]] = True
        end = runner.step()
        true_state[:] = truth.map(world)
        over = end.idx[end.attempt_over]
        for i, goal in zip(over, end.outcome[end.attempt_over] == GOAL):
            active[i] = False
            if not goal:
                continue
            length = int(runner.attempt_primitives[i])
            got = {k: v[i, :length].copy() for k, v in trace.items()}
            c = count_mappings(got["state"], got["true"], got["begin"])
            for u in UNITS:
                totals[u] += c[u]
            tally["attempts"] += 1
            tally["errors"] += c["errors"]
            tally["both_seen"] += int((S.ball_visible(got["true"]) & S.goal_visible(got["true"])).sum())
            key = (0, int(start_of[i])) if length <= max_rows else (1, length, int(start_of[i]))
            if shot is None or key < shot[0]:
                shot = (key, int(start_of[i]), got)
        place(over)
    res = _result(totals, tally, episodes)
    res["shot"] = _shot(shot[1], shot[2], max_rows) if shot else {"start": None, "rows": [], "text": ""}
    res["settings"] = {"seed": seed, "mapper": mapper, "noise": noise, "delay_frames": delay_frames,
                       "starts": "paper", "episodes": episodes}
    res["rows"] = csv_rows(res)
    res["files"] = []
    if out:
        os.makedirs(out, exist_ok=True)
        write_csv(os.path.join(out, "table1.csv"), res["rows"])
        atomic_write(os.path.join(out, "table1_shot.txt"), (res["shot"]["text"] + "\n").encode())
        res["files"] = [os.path.join(out, "table1.csv"), os.path.join(out, "table1_shot.txt")]
    return res


def _result(totals: dict, tally: dict, episodes: int) -> dict:
    frames = int(totals["per_frame"].sum())
    shares = {u: (dict(zip(MAPPING_CLASSES, (float(x) for x in totals[u] / totals[u].sum())))
                  if totals[u].sum() else None) for u in UNITS}
    return {"counts": {u: [int(x) for x in totals[u]] for u in UNITS}, "shares": shares, "frames": frames,
            "state_steps": int(totals["per_state_step"].sum()), "attempts": tally["attempts"], "episodes": episodes,
            "success_rate": tally["attempts"] / episodes,
            "errors_per_frame": tally["errors"] / frames if frames else None,
            "both_seen": tally["both_seen"] / frames if frames else None}


def _shot(start: int, got: dict, max_rows: int) -> dict:
    """Table 1 rows of one shot: time step, state step (where an action begins), mapped
    ball and goal ('*' on wrong sub-states), action (L, R wheel), number of errors."""
    rows, step = [], 0
    for t in range(len(got["state"])):
        s, true, a = int(got["state"][t]), int(got["true"][t]), int(got["action"][t])
        step += bool(got["begin"][t])
        ball, goal, errors = marked_labels(s, true)
        rows.append({"time_step": t + 1, "state_step": step if got["begin"][t] else None, "ball": ball,
                     "goal": goal, "left": ACTION_LABELS[a][0], "right": ACTION_LABELS[a][1], "errors": errors,
                     "state": s, "true_state": true, "true": S.label(true)})
    left_out = max(0, len(rows) - max_rows)
    rows = rows[left_out:]
    head = f"{'time step':>9} {'state step':>10}  {'ball':<8} {'goal':<13} {'L':>1} {'R':>1}  {'# errors':>8}  true state"
    lines = [f"successful shot from 'paper' start #{start}: {len(got['state'])} time steps, {step} state steps"
             + (f" (the first {left_out} time steps left out)" if left_out else ""), head, "-" * len(head)]
    for r in rows:
        st = "" if r["state_step"] is None else str(r["state_step"])
        err = str(r["errors"]) if r["errors"] else ""
        lines.append(f"{r['time_step']:>9} {st:>10}  {r['ball']:<8} {r['goal']:<13} {r['left']:>1} {r['right']:>1}  "
                     f"{err:>8}  {r['true']}")
    lines.append("outcome: goal")
    return {"start": start, "rows": rows, "text": "\n".join(lines)}


def csv_rows(res: dict) -> list[dict]:
    """One row per unit (frame, state step): our counts and shares, the paper's beside them."""
    rows = []
    for u in UNITS:
        ours, paper = res["counts"][u], PAPER_TABLE1[u]
        row = {"unit": u, "n": sum(ours)}
        row.update({c: x for c, x in zip(MAPPING_CLASSES, ours)})
        row.update({f"{c}_share": (x / sum(ours) if sum(ours) else float("nan")) for c, x in zip(MAPPING_CLASSES, ours)})
        row.update({"paper_n": sum(paper)})
        row.update({f"paper_{c}_share": x / sum(paper) for c, x in zip(MAPPING_CLASSES, paper)})
        row.update(paper_text_correct=PAPER_TEXT["correct"], paper_text_wrong=PAPER_TEXT["wrong"],
                   attempts=res["attempts"], episodes=res["episodes"])
        rows.append(row)
    return rows


def counts_text(res: dict) -> str:
    """Our shares (counts) beside Table 1's and the paper's text, one line per unit."""
    head = ["", "fully correct", "partly correct", "completely wrong", "n", "paper Table 1 (c/p/w of n)", "paper text"]
    lines = []
    for u in UNITS:
        ours, paper = res["counts"][u], PAPER_TABLE1[u]
        tot = sum(ours)
        cells = [UNIT_LABELS[u]] + [f"{fmt_pct(x / tot if tot else None)} ({x})" for x in ours] + [str(tot)]
        cells.append(" / ".join(fmt_pct(x / sum(paper)) for x in paper) + f" of {sum(paper)}")
        cells.append(f"~{fmt_pct(PAPER_TEXT['correct'])} / - / {fmt_pct(PAPER_TEXT['wrong'])}")
        lines.append(cells)
    return fixed_width(head, lines)
