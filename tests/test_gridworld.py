"""Tests for core/experiments/gridworld.py (Asada et al. 1996, Section 5.3 / Fig. 6)."""
import argparse
import json

import numpy as np
import pytest

from core.experiments import gridworld as gw
from core.experiments.fits import fit_exponential, fit_linear
from core.learning.lem import shift_check

G, P = gw.GAMMA, gw.P_MOVE
LEFT, RIGHT, UP, DOWN = range(4)


def test_value_iteration_2x2_hand_worked():
    # 2x2 grid, goal (1,1).  Cell (1,0): "up" reaches the goal w.p. 3/4, else stays:
    #   V10 = 0.75 * 1 + 0.25 * 0.9 * V10  ->  V10 = 0.75 / 0.775
    # Cell (0,0): "right"/"up" reach a distance-1 cell:  V00 = 0.675 V10 / 0.775.
    v10 = 0.75 / 0.775
    v00 = 0.675 * v10 / 0.775
    q = gw.value_iteration(2)
    s00, s10, s01, goal = (gw.state_index(0, 0, 2), gw.state_index(1, 0, 2),
                           gw.state_index(0, 1, 2), gw.goal_index(2))
    np.testing.assert_allclose(q[s10], [P * G * v00 + (1 - P) * G * v10,  # left -> (0,0)
                                        (1 - P) * G * v10,  # right: off grid (0) or stay
                                        v10,  # up -> goal
                                        (1 - P) * G * v10], atol=1e-10)  # down: off grid
    np.testing.assert_allclose(q[s00], [(1 - P) * G * v00, v00, v00, (1 - P) * G * v00], atol=1e-10)
    np.testing.assert_allclose(q[s01, RIGHT], v10, atol=1e-10)  # symmetric
    assert np.all(q[goal] == 0)
    mask = gw.optimal_action_mask(q)
    assert mask[s00].tolist() == [False, True, True, False]
    assert mask[s10].tolist() == [False, False, True, False]


@pytest.mark.parametrize("n", [3, 5])
def test_value_depends_only_on_distance(n):
    v = gw.value_iteration(n).max(axis=1)
    for d, cells in enumerate(gw.distance_sets(n), start=1):
        expected = (0.75 / 0.775) * (0.675 / 0.775) ** (d - 1)
        np.testing.assert_allclose(v[cells], expected, atol=1e-10)


def test_distance_sets_sizes():
    sets = gw.distance_sets(5)
    assert len(sets) == gw.depth(5) == 8
    assert [len(s) for s in sets] == [2, 3, 4, 5, 4, 3, 2, 1]
    assert sets[-1] == [gw.state_index(0, 0, 5)]


def test_greedy_is_optimal_vectorised():
    n = 2
    mask = gw.optimal_action_mask(gw.value_iteration(n))
    q = np.zeros((4, 4))
    ok = gw.greedy_is_optimal(q, mask, gw.goal_index(n))
    assert ok.tolist() == [False, False, False, True]  # all-zero rows are not optimal
    q[gw.state_index(0, 0, n), UP] = 0.1
    q[gw.state_index(1, 0, n), UP] = 0.2
    q[gw.state_index(0, 1, n), LEFT] = 0.3  # wrong action is greedy
    ok = gw.greedy_is_optimal(q, mask, gw.goal_index(n))
    assert ok.tolist() == [True, True, False, True]


@pytest.mark.parametrize("method", gw.METHODS)
def test_q_learning_reaches_optimal_greedy_policy(method):
    n = 3
    r = gw.search_time(n, method, np.random.default_rng(3), max_steps=200_000)
    assert not r["censored"] and r["goals"] > 0
    mask = gw.optimal_action_mask(gw.value_iteration(n))
    assert gw.greedy_is_optimal(r["Q"], mask, gw.goal_index(n)).all()
    # the search time is the *first* step with an optimal greedy policy
    r2 = gw.search_time(n, method, np.random.default_rng(3), max_steps=r["steps"] - 1)
    assert r2["censored"] and r2["steps"] == r["steps"] - 1
    assert not gw.greedy_is_optimal(r2["Q"], mask, gw.goal_index(n)).all()


def test_lem_shift_rule():
    """The grid world uses the soccer trainer's shift rule (core.learning.lem.shift_check)."""
    eps_factor = gw.ALPHA * (1 - gw.GAMMA) / gw.GAMMA  # Eqn (8): 0.25 * 0.1 / 0.9
    now = np.array([0.9, 0.8])
    thr = eps_factor * now.sum()  # = 0.04722...
    assert shift_check(now, now, gw.ALPHA, gw.GAMMA).shift  # no change at all
    assert shift_check(now, now - [0.9 * thr, 0.0], gw.ALPHA, gw.GAMMA).shift  # DeltaQ just below epsilon
    assert not shift_check(now, now - [0.6 * thr, 0.6 * thr], gw.ALPHA, gw.GAMMA).shift  # 1.2 eps
    assert not shift_check(now, [0.0, 0.0], gw.ALPHA, gw.GAMMA).shift  # just learned: big change
    # set never reached: DeltaQ = 0 = epsilon, must not shift (guard)
    assert not shift_check([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], gw.ALPHA, gw.GAMMA).shift


def test_lem_walks_through_the_sets():
    r = gw.search_time(6, "lem", np.random.default_rng(1), max_steps=500_000)
    assert not r["censored"]
    assert len(r["shifts"]) >= 3 and r["shifts"] == sorted(r["shifts"])
    assert gw.search_time(6, "fixed", np.random.default_rng(1), max_steps=500_000)["shifts"] == []


def test_same_seed_same_search_time_and_cap():
    a = gw.search_time(4, "lem", np.random.default_rng(42))
    b = gw.search_time(4, "lem", np.random.default_rng(42))
    assert a["steps"] == b["steps"] and np.array_equal(a["Q"], b["Q"])
    c = gw.search_time(6, "fixed", np.random.default_rng(0), max_steps=50)
    assert c["censored"] and c["steps"] == 50
    with pytest.raises(ValueError):
        gw.search_time(3, "nope", np.random.default_rng(0))


def test_fits():
    k = np.array([2, 4, 6, 8])
    lin = fit_linear(k, 3 * k + 1)
    assert lin["slope"] == pytest.approx(3) and lin["r2"] == pytest.approx(1)
    ex = fit_exponential(k, 5 * 2.0 ** k)
    assert ex["base"] == pytest.approx(2) and ex["r2"] == pytest.approx(1)
    assert fit_linear([2], [1]) is None


def test_fig6_shape_lem_beats_fixed_start():
    res = gw.run_fig6([3, 6], seeds=5, seed=0, max_steps=1_000_000)
    assert res["k"] == [4, 10]
    assert set(res) >= {"k", "lem", "fixed", "random", "fits"}
    assert not any(res["censored"]["fixed"])
    # at k = 10 the fixed-start search is many times slower than LEM (5x-14x over base
    # seeds 0..7; the gap is only ~1.5x-4x at k = 4)
    assert res["fixed"][-1] > 4 * res["lem"][-1]
    assert res["fixed"][-1] / res["fixed"][0] > res["lem"][-1] / res["lem"][0]
    for m in gw.METHODS:  # every attempt takes at least one step; more cells, more attempts
        assert all(1 <= a <= s for a, s in zip(res["attempts"][m], res[m]))
    assert res["attempts"]["lem"][1] > res["attempts"]["lem"][0]
    again = gw.run_fig6([6], seeds=5, seed=0, max_steps=1_000_000)
    assert again["lem"] == res["lem"][1:]  # a number does not depend on the other sizes


def test_cli_json(tmp_path, capsys):
    from app.commands import gridworld as cmd

    parser = argparse.ArgumentParser()
    cmd.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["gridworld", "--k", "2,4", "--seeds", "3", "--json",
                              "--out", str(tmp_path)])
    assert args.func(args) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    data = json.loads(last)
    assert data["k"] == [2, 4] and set(data) == {"k", "lem", "fixed", "random", "fits", "lem_attempts",
                                                 "fixed_attempts", "random_attempts", "lem_schedule_steps",
                                                 "fits_attempts"}
    assert len(data["lem_attempts"]) == 2 and all(a is None or a >= 1 for a in data["lem_attempts"])
    assert (tmp_path / "fig6.csv").read_text().startswith("k,n,lem,fixed,random")
    assert (tmp_path / "fig6.png").stat().st_size > 1000
    with pytest.raises(ValueError):
        cmd.run(parser.parse_args(["gridworld", "--k", "3"]))


def test_running_the_lem_schedule_out_keeps_the_search_time():
    """run_schedule only goes on after the search ended: same search time, and the shifts
    then cover every set, with the attempts made at each."""
    for seed in range(4):
        plain = gw.search_time(5, "lem", np.random.default_rng(seed))
        full = gw.search_time(5, "lem", np.random.default_rng(seed), run_schedule=True)
        assert full["steps"] == plain["steps"] and full["censored"] == plain["censored"]
        assert full["shifts"][:len(plain["shifts"])] == plain["shifts"]
        assert len(full["shifts"]) == gw.depth(5) and len(full["shift_attempts"]) == gw.depth(5)
        assert full["shift_attempts"] == sorted(full["shift_attempts"]) and full["attempts"] == plain["attempts"]
