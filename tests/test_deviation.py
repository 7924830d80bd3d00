"""The state-action deviation ablation (paper 4.2, Fig 3): one-primitive actions beside the
state-change ones, in the runner, the trainer, checkpoints, the evaluation and the
``lemsoccer experiment deviation`` command. The default's results stay pinned in
tests/test_pinned.py."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from core.experiments.controllers import make_controller
from core.experiments.deviation import (
    RUNS,
    aggregate,
    comparison_text,
    deviation,
    json_summary,
    mean_curve,
)
from core.experiments.evaluate import evaluate
from core.files import checkpoints as ckf
from core.learning.config import TrainConfig
from core.learning.runner import ACTION_MODES, ActionRunner, action_cap, action_ends
from core.learning.training import Trainer
from core.params import Params
from core.perception.mapper import GeometricMapper
from core.sim.starts import sample_anywhere
from core.sim.world import NONE, World


def test_action_cap_per_mode_leaves_params_alone():
    params = Params()
    assert ACTION_MODES == ("state-change", "primitive")
    assert action_cap("state-change", params) == params.actions.max_primitives_per_action == 50
    assert action_cap("primitive", params) == 1
    assert params.actions.max_primitives_per_action == 50
    with pytest.raises(ValueError):
        action_cap("nope", params)
    # the one rule with the cap of 1: every action ends after its first primitive, state changed or not
    same = np.array([5, 5])
    ended, truncated = action_ends(same, same, np.array([NONE, NONE]), np.array([1, 1]), np.array([1, 7]), 1000, 1)
    assert ended.all() and not truncated.any()


def test_primitive_runner_ends_every_action_after_one_primitive():
    n = 32
    params = Params()
    robot, theta, ball = sample_anywhere(np.random.default_rng(1), n, params)
    runner = ActionRunner(World(n), GeometricMapper(n), params, actions="primitive")
    assert runner.action_cap == 1 and ActionRunner(World(1), GeometricMapper(1)).action_cap == 50
    runner.place(np.arange(n), robot, theta, ball)
    rng = np.random.default_rng(2)
    for _ in range(20):
        live = np.flatnonzero(runner.action < 0)
        live = live[runner.last_outcome[live] == NONE]
        runner.begin(live, rng.integers(9, size=len(live)))
        end = runner.step()
        assert set(end.idx) == set(live) and (end.primitives == 1).all()


def test_primitive_trainer_learns_per_primitive_and_resumes(tmp_path):
    config = TrainConfig(steps=30_000, fields=32, dt=300, seed=4, actions="primitive", checkpoint_every=10_000)
    whole = Trainer(config)
    whole.run()
    assert whole.updates == whole.primitives  # one Eqn 3 update per field and primitive
    assert 0.3 < whole.summary()["self_loop_share"] <= 1.0
    cut = Trainer(config)
    cut.run(steps=20_000, on_checkpoint=ckf.CheckpointWriter(str(tmp_path)))
    resumed, _, refused = Trainer.resume(str(tmp_path))
    assert resumed.config.actions == "primitive" and resumed.sim.runner.action_cap == 1 and not refused
    resumed.run()
    np.testing.assert_array_equal(whole.q, resumed.q)
    assert whole.self_loops == resumed.self_loops


def test_unknown_action_modes_are_refused():
    with pytest.raises(ValueError, match="actions must be one of"):
        TrainConfig(actions="nope").validate()
    with pytest.raises(ValueError):
        Trainer(TrainConfig(actions="nope", fields=4))
    with pytest.raises(ValueError):
        evaluate(make_controller("random"), episodes=2, actions="nope")


def test_primitive_evaluation_counts_one_primitive_a_step():
    r = evaluate(make_controller("random"), episodes=20, seed=3, actions="primitive")
    np.testing.assert_array_equal(r.actions, r.primitives)
    assert r.summary()["actions"] == "primitive"
    d = evaluate(make_controller("random"), episodes=20, seed=3)
    assert d.summary()["actions"] == "state-change" and (d.actions <= d.primitives).all()
    assert 0.0 <= d.self_loop_share() < r.self_loop_share() <= 1.0


def test_tiny_deviation_run(tmp_path):
    res = deviation(episodes=50, seed=0, steps=200_000, fields=128, out=str(tmp_path))
    rows = {r["run"]: r for r in res["rows"]}
    assert set(rows) == set(RUNS) == set(res["summaries"]) and res["seeds"] == [0]
    for r in rows.values():
        assert 0.0 <= r["train_self_loop_share"] <= 1.0 and 0.0 <= r["eval_self_loop_share"] <= 1.0
        assert 0.0 <= r["ci95_lo"] <= r["success"] <= r["ci95_hi"] <= 1.0 and r["ci_over"] == "attempts"
    assert rows["primitive"]["train_self_loop_share"] > rows["state-change"]["train_self_loop_share"] + 0.3
    assert res["k"] > 1.0 and rows["primitive-matched-gamma"]["gamma"] == pytest.approx(0.8 ** (1 / res["k"]))
    # the same budget and the same LEM schedule for the three runs
    budget = {r["train_steps"] for r in res["seed_rows"]}
    assert len(budget) == 1 and 200_000 <= budget.pop() < 200_000 + 128
    assert all(res["curves"][n][0] for n in RUNS)
    assert sorted(p.rsplit("/", 1)[1] for p in res["files"]) == ["deviation.csv", "deviation.png",
                                                                  "deviation_curves.csv", "deviation_seeds.csv"]
    assert (tmp_path / "deviation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _row(run, seed, success, episodes=100, steps=10.0):
    goals = round(success * episodes)
    return {"run": run, "seed": seed, "gamma": 0.8, "success": success, "ci95_lo": 0.0, "ci95_hi": 1.0,
            "goals": goals, "outs": 0, "timeouts": episodes - goals, "episodes": episodes,
            "mean_steps": steps if goals else float("nan"), "mean_time_steps": 5 * steps if goals else float("nan"),
            "train_self_loop_share": 0.1 * (seed + 1), "eval_self_loop_share": 0.2, "lem_shifts": 2,
            "final_sum_max_q": 40.0}


def test_aggregate_over_seeds():
    rows = [_row("state-change", s, x) for s, x in enumerate((0.80, 0.84, 0.82, 0.86, 0.78))]
    rows += [_row("primitive", s, 0.0) for s in range(5)]
    rows += [_row("primitive-matched-gamma", 0, 0.10, steps=20.0), _row("primitive-matched-gamma", 1, 0.30, steps=40.0)]
    agg = {r["run"]: r for r in aggregate(rows)}
    sc, p, pm = agg["state-change"], agg["primitive"], agg["primitive-matched-gamma"]
    assert sc["seeds"] == 5 and sc["ci_over"] == "seeds" and sc["success"] == pytest.approx(0.82)
    # t interval over 5 seeds: 0.82 +- 2.776 * std / sqrt(5), std = 0.0316
    half = 2.7764 * np.std([0.80, 0.84, 0.82, 0.86, 0.78], ddof=1) / np.sqrt(5)
    assert sc["ci95_lo"] == pytest.approx(min(0.82 - half, sc["ci95_pooled_lo"]), abs=1e-4)
    assert sc["ci95_lo"] < 0.8 and sc["ci95_hi"] > 0.84
    assert sc["train_self_loop_share"] == pytest.approx(0.3)
    # all seeds at 0%: the interval is Wilson's on the 500 pooled attempts, not of zero width
    assert p["success"] == 0.0 and p["ci95_lo"] == 0.0 and 0.0 < p["ci95_hi"] < 0.01 and math.isnan(p["mean_steps"])
    # mean steps over every goal: 10 goals of 20 steps and 30 of 40
    assert pm["mean_steps"] == pytest.approx((10 * 20 + 30 * 40) / 40) and pm["goals"] == 40
    assert pm["ci95_lo"] == 0.0 and pm["ci95_hi"] == 1.0  # t(0.975, 1) = 12.7: clipped
    summary = json_summary(aggregate(rows))
    assert summary["primitive"] == {"success_rate": 0.0, "ci95": [0.0, p["ci95_hi"]], "mean_steps": None}
    json.dumps(summary, allow_nan=False)
    text = comparison_text({"rows": aggregate(rows), "seeds": list(range(5)), "k": 10.0, "gamma_p": 0.978})
    assert "mean over 5 seeds" in text and "not only discounting" in text
    closed = [dict(r, success=0.7) if r["run"] == "primitive-matched-gamma" else r for r in aggregate(rows)]
    assert "closes most of the gap" in comparison_text({"rows": closed, "seeds": [0], "k": 10.0, "gamma_p": 0.978})


def test_mean_curve_interpolates_seeds_onto_one_grid():
    grid, mean = mean_curve([[(0, 0.0), (100, 10.0)], [(0, 2.0), (50, 2.0), (100, 4.0)]], 100)
    assert grid[0] == 0 and grid[-1] == 100 and len(grid) == len(mean)
    assert mean[0] == pytest.approx(1.0) and mean[-1] == pytest.approx(7.0)
    i = int(np.argmin(np.abs(grid - 50)))
    assert mean[i] == pytest.approx((grid[i] / 10 + 2.0 + (grid[i] - 50) / 25 * (grid[i] > 50)) / 2, abs=1e-9)


def test_cli_json_last_line(tmp_path):
    r = subprocess.run([sys.executable, "-m", "app.cli", "experiment", "deviation", "--steps", "20000",
                        "--episodes", "10", "--workers", "1", "--seeds", "3..4", "--quiet", "--out", str(tmp_path),
                        "--json"], capture_output=True, text=True, timeout=300, check=False)
    assert r.returncode == 0, r.stderr
    last = json.loads(r.stdout.strip().splitlines()[-1])
    assert set(last) == {"state-change", "primitive", "primitive-matched-gamma"}
    for v in last.values():
        assert set(v) == {"success_rate", "ci95", "mean_steps"} and len(v["ci95"]) == 2
    assert "2 seeds (3..4)" in r.stdout
    assert (tmp_path / "deviation.png").exists()
    seeds = (tmp_path / "deviation_seeds.csv").read_text().splitlines()
    assert len(seeds) == 1 + 2 * 3 and {line.split(",")[1] for line in seeds[1:]} == {"3", "4"}


def test_cli_refuses_bad_seeds(tmp_path):
    r = subprocess.run([sys.executable, "-m", "app.cli", "experiment", "deviation", "--seeds", "4..1",
                        "--quiet", "--out", str(tmp_path)], capture_output=True, text=True, timeout=60, check=False)
    assert r.returncode == 2 and "seeds must look like" in r.stderr
