import numpy as np
import pytest

from core.learning.lem import (
    ALL_SEEN,
    Curriculum,
    delta_q,
    epsilon,
    shift_check,
    state_sets,
)
from core.params import Params
from core.perception.mapper import GeometricMapper
from core.sim.starts import sample_in_states
from core.spaces import states as S


def test_goal_size_sets_partition_the_243_seen_states():
    sets = state_sets("goal-size")
    assert [int(m.sum()) for m in sets] == [81, 81, 81]
    assert not (sets[0] & sets[1]).any()
    assert ((sets[0] | sets[1] | sets[2]) == ALL_SEEN).all()
    comp = S.substate_components(np.arange(319))
    assert (comp["goal_size"][sets[0]] == S.NEAR).all()
    assert (comp["goal_size"][sets[2]] == S.FAR).all()


def test_ball_position_sets():
    s1, s2 = state_sets("ball-position")
    assert s1.sum() == 81 and s2.sum() == 162
    comp = S.substate_components(np.arange(319))
    assert (comp["ball_pos"][s1] == S.CENTRE).all()


def test_eqn8_epsilon():
    q = np.zeros((319, 9))
    mask = state_sets("goal-size")[0]
    q[np.flatnonzero(mask)[:4], 2] = [0.5, 0.5, 1.0, 1.0]
    assert epsilon(q[mask].max(axis=1).sum(), alpha=0.25, gamma=0.8) == pytest.approx(0.25 * 0.2 / 0.8 * 3.0)


def test_shift_rule_on_a_constructed_table():
    cur = Curriculum("lem-goal-size", alpha=0.25, gamma=0.8, dt=100)
    s1 = np.flatnonzero(state_sets("goal-size")[0])
    q = np.zeros((319, 9))
    # all zero: nothing reached the goal yet, never converged
    cur.check(q, 0, 100)
    cur.check(q, 0, 200)
    assert cur.stage == 1
    q[s1, 0] = 0.5
    rec = cur.check(q, 0, 300)          # big change: delta 40.5 > eps 5.06
    assert cur.stage == 1 and rec["delta_q"] > rec["epsilon"]
    q[s1[:10], 0] += 0.01               # delta 0.1 < eps = 0.0625 * (40.5 + 0.1)
    rec = cur.check(q, 1000, 400)
    assert rec["shifted"] and cur.stage == 2
    assert cur.shifts == [{"step": 1000, "updates": 400, "to_stage": 2}]
    # the first check of stage 2 only records (Q of S_2 all zero -> not reached)
    rec = cur.check(q, 1100, 500)
    assert cur.stage == 2


def test_partial_knowledge_stops_after_stage_j():
    cur = Curriculum("lem-goal-size", dt=10, stop_after=1)
    q = np.full((319, 9), 0.3)
    for k in range(5):
        cur.check(q, k, k * 10)
    assert cur.stage == 1 and cur.converged


def test_delta_q_is_eqn5():
    q = np.zeros((319, 9))
    prev = np.zeros(319)
    mask = np.zeros(319, bool)
    mask[[1, 2]] = True
    q[1, 3], q[2, 0], q[5, 0] = 0.2, 0.1, 9.0  # row 5 is outside the set
    assert delta_q(q[mask].max(axis=1), prev[mask]) == pytest.approx(0.3)


@pytest.mark.parametrize("k", [0, 1, 2])
def test_start_sampling_lands_in_the_set(k):
    params = Params()
    mapper = GeometricMapper(1)
    mask = state_sets("goal-size")[k]
    rng = np.random.default_rng(k)
    robot, theta, ball, s = sample_in_states(rng, 200, mask, mapper, params)
    assert mask[s].all()
    # re-mapping the drawn poses gives the same states (the draw is honest)
    assert (mapper.map_poses(robot, theta, ball) == s).all()
    assert (np.abs(robot) <= 1.5).all() and (np.abs(ball) <= 1.5).all()
    # the draw covers much of the set, not a handful of states
    assert len(np.unique(s)) > 20


def test_the_curriculum_shifts_exactly_when_shift_check_says():
    """Curriculum.check delegates to the one shift rule: same inputs, same verdict."""
    rng = np.random.default_rng(0)
    cur = Curriculum("lem-goal-size", alpha=0.25, gamma=0.8, dt=100)
    q = np.zeros((319, 9))
    prev = None
    for k in range(40):
        q[rng.integers(0, 319, 30), rng.integers(0, 9, 30)] += rng.random(30) * 0.5 ** (k / 4)
        mask = cur.start_mask
        maxq = q.max(axis=1)
        expected = shift_check(maxq[mask], None if prev is None else prev[mask], 0.25, 0.8)
        stage = cur.stage
        rec = cur.check(q, k, k * 100)
        assert rec["shifted"] == (expected.shift and stage < cur.m)
        assert rec["epsilon"] == expected.epsilon
        prev = maxq
