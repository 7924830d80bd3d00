"""The evaluation protocol: fixed seeded starts, identical counting, Wilson intervals."""
import importlib.util
import math

import numpy as np
import pytest

from core.experiments.controllers import LearnedController, make_controller
from core.experiments.evaluate import (
    TIMEOUT,
    EvalResult,
    approach_angle,
    draw_starts,
    evaluate,
    run_batch,
    wilson_interval,
)
from core.learning.lem import ALL_SEEN
from core.learning.runner import ActionRunner
from core.params import Params
from core.perception.mapper import GeometricMapper
from core.sim.world import GOAL, OUT, World
from core.spaces import states as S
from core.spaces.actions import N_ACTIONS

HAS_VISION = importlib.util.find_spec("core.perception.vision") is not None


# ------------------------------------------------------------------ Wilson
@pytest.mark.parametrize("k, n, lo, hi", [
    # Newcombe (1998), Statistics in Medicine 17:857, Table I, method 3 (Wilson score)
    (81, 263, 0.2553, 0.3662),
    (15, 148, 0.0624, 0.1605),
    (0, 20, 0.0, 0.1611),
    (1, 29, 0.0061, 0.1718),
])
def test_wilson_interval_matches_published_values(k, n, lo, hi):
    got = wilson_interval(k, n)
    assert got[0] == pytest.approx(lo, abs=5e-5) and got[1] == pytest.approx(hi, abs=5e-5)


def test_wilson_interval_is_symmetric_and_bounded():
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(1 - hi) and 0 < lo < 0.5 < hi < 1
    assert wilson_interval(10, 10)[1] == 1.0 and wilson_interval(0, 10)[0] == 0.0


# ------------------------------------------------------------------ starts
def test_starts_are_seeded_prefix_stable_and_all_seen():
    a = draw_starts(300, seed=4)
    b = draw_starts(300, seed=4)
    c = draw_starts(120, seed=4)
    for x, y, z in zip(a, b, c):
        assert np.array_equal(x, y) and np.array_equal(x[:120], z)
    assert not np.array_equal(draw_starts(300, seed=5)[0], a[0])
    robot, theta, ball = a
    s = GeometricMapper(1).map_poses(robot, theta, ball)
    assert ALL_SEEN[s].all()
    p = Params().field
    assert np.all(np.abs(robot) <= p.half - p.robot_length / 2) and np.all(np.abs(ball) <= p.half)


def test_start_kinds():
    r, t, b = draw_starts(50, seed=0, kind="anywhere")
    assert r.shape == (50, 2) and t.shape == (50,) and b.shape == (50, 2)
    r, t, b = draw_starts(50, seed=0, kind="lem")
    assert ALL_SEEN[GeometricMapper(1).map_poses(r, t, b)].all()
    with pytest.raises(ValueError):
        draw_starts(5, kind="nowhere")


def test_approach_angle_on_hand_placed_starts():
    ball = np.array([[0.0, 0.5], [0.0, 0.5], [0.0, 0.5], [0.5, 1.0]])
    robot = np.array([[0.0, -0.5],   # straight behind the ball on its line to the goal
                      [1.0, 0.5],    # beside it
                      [0.0, 1.2],    # between ball and goal
                      [1.0, 1.0]])   # to its right: pushing left is 45 deg off the ball-goal line
    want = [0.0, 90.0, 180.0, 45.0]
    assert np.allclose(approach_angle(robot, ball), want, atol=1e-9)


def test_paper_starts_are_the_seen_starts_behind_the_ball():
    from dataclasses import replace

    r, t, b = draw_starts(400, seed=3)  # the default kind
    assert ALL_SEEN[GeometricMapper(1).map_poses(r, t, b)].all()
    ang = approach_angle(r, b)
    assert ang.max() <= Params().evaluation.approach_max_deg
    # they are the seen starts of the same seed with a small enough angle, in the same order
    sr, st, sb = draw_starts(4000, seed=3, kind="seen")
    keep = approach_angle(sr, sb) <= 30.0
    assert np.array_equal(sr[keep][:len(r)], r[:keep.sum()]) and keep.sum() >= 400
    # prefix stable and seeded like the others; the angle is a setting
    assert np.array_equal(draw_starts(100, seed=3)[0], r[:100])
    wide = Params(evaluation=replace(Params().evaluation, approach_max_deg=90.0))
    assert approach_angle(*draw_starts(400, seed=3, params=wide)[::2]).max() > 30.0
    with pytest.raises(ValueError):
        draw_starts(5, params=Params(evaluation=replace(Params().evaluation, approach_max_deg=0.0)))


# --------------------------------------------------------------- protocol
def test_same_seed_same_numbers():
    for name in ("random", "fuzzy", "servo2"):
        a = evaluate(make_controller(name), episodes=60, seed=2).summary()
        b = evaluate(make_controller(name), episodes=60, seed=2).summary()
        a.pop("seconds"), b.pop("seconds")
        assert a == b, name


def test_batches_give_the_same_attempts():
    c = make_controller("fuzzy")
    one = evaluate(c, episodes=40, seed=1, max_primitives=200)
    split = evaluate(c, episodes=40, seed=1, max_primitives=200, batch=16)
    assert np.array_equal(one.outcome, split.outcome) and np.array_equal(one.actions, split.actions)


def _action_runner_attempts(controller, robot, theta, ball, cap):
    """The same attempts through ActionRunner, the learner's own loop."""
    params = Params()
    params = params.__class__(actions=params.actions.__class__(max_primitives_per_attempt=cap))
    n = len(theta)
    runner = ActionRunner(World(n), GeometricMapper(n), params)
    idx = np.arange(n)
    runner.place(idx, robot, theta, ball)
    runner.begin(idx, controller.choose(idx, runner.state[idx]))
    outcome = np.zeros(n, dtype=np.int8)
    done = np.zeros(n, dtype=bool)
    while not done.all():
        end = runner.step()
        over = end.attempt_over
        outcome[end.idx[over]] = np.where(end.truncated[over], TIMEOUT, end.outcome[over])
        done[end.idx[over]] = True
        cont = end.idx[~over]
        if len(cont):
            runner.begin(cont, controller.choose(cont, runner.state[cont]))
    return outcome, runner.attempt_actions.copy(), runner.attempt_primitives.copy()


def test_counting_matches_action_runner():
    rng = np.random.default_rng(7)
    q = rng.random((S.N_STATES, N_ACTIONS))
    c = LearnedController(q)
    robot, theta, ball = draw_starts(48, seed=3)
    cap = 300
    got = run_batch(c, robot, theta, ball, max_primitives=cap)
    out, actions, prims = _action_runner_attempts(c, robot, theta, ball, cap)
    assert np.array_equal(got["outcome"], out)
    assert np.array_equal(got["actions"], actions)
    assert np.array_equal(got["primitives"], prims)


def test_attempts_end_on_goal_out_or_the_cap():
    res = evaluate(make_controller("random"), episodes=50, seed=0, max_primitives=40)
    assert set(np.unique(res.outcome)) <= {GOAL, OUT, TIMEOUT}
    assert res.primitives.max() <= 40
    assert np.all(res.primitives[res.outcome == TIMEOUT] == 40)
    assert np.all(res.actions >= 1) and np.all(res.actions <= res.primitives)


def test_a_ball_on_the_goal_line_is_scored():
    # robot 0.5 m below the goal mouth, facing it, ball just in front: forward scores
    robot = np.array([[0.0, 0.6]])
    theta = np.array([math.pi / 2])
    ball = np.array([[0.0, 0.95]])
    for name in ("fuzzy", "servo1", "servo2"):
        got = run_batch(make_controller(name), robot, theta, ball)
        assert got["outcome"][0] == GOAL, name
        assert got["primitives"][0] < 30


def test_summary_counts_steps_over_successes_only():
    res = EvalResult("x", outcome=np.array([GOAL, OUT, GOAL, TIMEOUT], dtype=np.int8),
                     actions=np.array([4, 100, 6, 300]), primitives=np.array([20, 500, 40, 1000]),
                     start_state=np.zeros(4, dtype=np.int64))
    s = res.summary()
    assert s["success_rate"] == 0.5 and s["goals"] == 2 and s["outs"] == 1 and s["timeouts"] == 1
    assert s["mean_steps"] == 5.0 and s["mean_time_steps"] == 30.0
    assert s["ci95"] == list(wilson_interval(2, 4))


def test_trails_are_recorded():
    res = evaluate(make_controller("servo2"), episodes=10, seed=0, record=[0, 7])
    for i in (0, 7):
        t = res.trails[i]
        assert len(t["robot"]) == res.primitives[i] + 1 == len(t["theta"])


def test_bad_settings_are_refused():
    with pytest.raises(ValueError):
        evaluate(make_controller("random"), episodes=0)
    with pytest.raises(ValueError):
        evaluate(make_controller("random"), episodes=5, mapper="sonar")


@pytest.mark.skipif(not HAS_VISION, reason="core.perception.vision (the vision mapper) is not in this tree yet")
def test_vision_mapper_runs():
    res = evaluate(make_controller("fuzzy"), episodes=6, seed=0, mapper="vision", max_primitives=60)
    assert res.episodes == 6


# -------------------------------------------------------------------- CLI
HAS_NOISE = importlib.util.find_spec("core.perception.noise") is not None


def main(argv):
    """Our two commands, parsed as app/cli.py would (without the other commands)."""
    import argparse

    from app.commands import evaluate as evaluate_cmd
    from app.commands import experiment as experiment_cmd

    parser = argparse.ArgumentParser(prog="lemsoccer")
    sub = parser.add_subparsers(dest="command", required=True)
    evaluate_cmd.register(sub)
    experiment_cmd.register(sub)
    args = parser.parse_args(argv)
    return args.func(args)


def _hand_q(tmp_path):
    from core.experiments.controllers import fuzzy_action
    from core.files.qtable import save_qtable

    q = np.zeros((S.N_STATES, N_ACTIONS))
    q[np.arange(S.N_STATES), fuzzy_action(np.arange(S.N_STATES))] = 1.0  # the fuzzy rules as a Q-table
    path = str(tmp_path / "q.npz")
    save_qtable(path, q)
    return path


def test_evaluate_command_json_last_line(tmp_path, capsys):
    import json

    path = _hand_q(tmp_path)
    assert main(["evaluate", "--controller", "learned", "--qtable", path, "--episodes", "30", "--json"]) == 0
    got = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert {"success_rate", "ci95", "mean_steps", "mean_time_steps", "episodes"} <= set(got)
    fuzzy = evaluate(make_controller("fuzzy"), episodes=30).summary()
    assert got["success_rate"] == fuzzy["success_rate"]  # same rules, same starts, same numbers
    with pytest.raises(ValueError, match="--qtable"):
        main(["evaluate", "--controller", "learned", "--episodes", "3"])


def test_experiment_table2_and_gamma_write_csv_and_png(tmp_path, capsys):
    out = str(tmp_path / "x")
    assert main(["experiment", "table2", "--qtable", _hand_q(tmp_path), "--episodes", "20", "--out", out]) == 0
    text = capsys.readouterr().out
    assert "72.3%" in text and "98.6%" in text and "78.5%" in text
    assert main(["experiment", "gamma", "--gammas", "0.6,0.9", "--steps", "20000", "--workers", "1", "--episodes", "20",
                 "--out", out, "--quiet"]) == 0
    for f in ("table2.csv", "table2.png", "table2_by_angle.csv", "gamma.csv", "gamma.png"):
        assert (tmp_path / "x" / f).stat().st_size > 0


def test_experiment_registry_is_a_dict_of_functions():
    from app.commands.experiment import EXPERIMENTS

    assert {"table2", "delay", "sim2real", "gamma"} <= set(EXPERIMENTS)
    assert all(callable(f) for f in EXPERIMENTS.values())


@pytest.mark.skipif(not HAS_NOISE, reason="core.perception.noise (sensor noise and delay) is not in this tree yet")
def test_delay_changes_what_the_policy_sees():
    c = make_controller("fuzzy")
    a = evaluate(c, episodes=40, seed=0, delay_frames=0, max_primitives=300)
    b = evaluate(c, episodes=40, seed=0, delay_frames=2, max_primitives=300)
    assert not (np.array_equal(a.outcome, b.outcome) and np.array_equal(a.primitives, b.primitives))


def test_final_loops_name_the_cycle_of_a_timed_out_attempt():
    from core.experiments.evaluate import TAIL, final_loops

    res = evaluate(make_controller("fuzzy"), episodes=60, seed=0, max_primitives=300)
    f = final_loops(res, top=3)
    assert f["timeouts"] == int((res.outcome == TIMEOUT).sum()) > 0
    assert 0 <= f["ball_lost"] <= f["timeouts"]
    pairs, count = f["loops"][0]
    assert count >= 1 and 1 <= len(pairs) <= TAIL
    from core.experiments.controllers import fuzzy_action

    assert all(a == fuzzy_action([s])[0] for s, a in pairs)  # the recorded actions are the rules'
