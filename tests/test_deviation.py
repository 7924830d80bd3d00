"""The state-action deviation ablation (paper 4.2, Fig 3): one-primitive actions beside the
state-change ones, in the runner, the trainer, checkpoints, the evaluation and the
``lemsoccer experiment deviation`` command. The default's results stay pinned in
tests/test_pinned.py."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from core.experiments.controllers import make_controller
from core.experiments.deviation import RUNS, deviation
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
    assert set(rows) == set(RUNS) == set(res["summaries"])
    for r in rows.values():
        assert 0.0 <= r["train_self_loop_share"] <= 1.0 and 0.0 <= r["eval_self_loop_share"] <= 1.0
        assert 0.0 <= r["success"] <= 1.0
    assert rows["primitive"]["train_self_loop_share"] > rows["state-change"]["train_self_loop_share"] + 0.3
    assert res["k"] > 1.0 and rows["primitive-matched-gamma"]["gamma"] == pytest.approx(0.8 ** (1 / res["k"]))
    assert all(res["curves"][n] for n in RUNS)
    assert sorted(p.rsplit("/", 1)[1] for p in res["files"]) == ["deviation.csv", "deviation.png",
                                                                  "deviation_curves.csv"]


def test_cli_json_last_line(tmp_path):
    r = subprocess.run([sys.executable, "-m", "app.cli", "experiment", "deviation", "--steps", "20000",
                        "--episodes", "10", "--workers", "1", "--quiet", "--out", str(tmp_path), "--json"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    last = json.loads(r.stdout.strip().splitlines()[-1])
    assert set(last) == {"state-change", "primitive", "primitive-matched-gamma"}
    for v in last.values():
        assert set(v) == {"success_rate", "ci95", "mean_steps"}
    assert (tmp_path / "deviation.png").exists()
