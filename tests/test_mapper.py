"""The geometric mapper's fast path (one stacked projection, classification without the
feature dict) gives exactly what ``classify(project_features(...))`` gives."""
import math

import numpy as np
import pytest

from core.params import Params
from core.perception.mapper import GeometricMapper, classify, project_features
from core.sim.starts import sample_anywhere
from core.sim.world import World

P = Params()


def poses(rng, n):
    """Random poses with the edge cases mixed in: headings along the axes, robots on and
    near the goal line, balls on the robot, behind and beside the camera."""
    robot = rng.uniform(-1.6, 1.6, (n, 2))
    ball = rng.uniform(-1.6, 1.6, (n, 2))
    theta = rng.uniform(-4.0, 4.0, n)
    k = n // 5
    theta[:k] = rng.choice([0.0, math.pi / 2, -math.pi / 2, math.pi, -math.pi, math.pi / 4], k)
    robot[k:2 * k, 1] = rng.choice([1.5, 1.48, 1.4, 1.6], k)
    robot[2 * k:3 * k, 0] = rng.choice([0.45, -0.45, 0.0], k)
    ball[3 * k:4 * k] = robot[3 * k:4 * k] + rng.normal(0.0, 0.05, (k, 2))
    return robot, theta, ball


def placed_world(robot, theta, ball) -> World:
    w = World(len(theta))
    for i in range(len(theta)):
        w.place(i, robot[i], theta[i], ball[i])
    return w


@pytest.mark.parametrize("n", [1, 2, 7, 1024, 5000])
def test_fast_states_equal_classify_of_features(n):
    rng = np.random.default_rng(n)
    robot, theta, ball = poses(rng, n)
    feat = project_features(robot, theta, ball, P.field, P.camera, P.states)
    bm = rng.choice(np.array([-1, 1], dtype=np.int8), n)
    gm = rng.choice(np.array([-1, 1], dtype=np.int8), n)
    m = GeometricMapper(n, P.field, P.camera, P.states)
    m.ball_memory[:], m.goal_memory[:] = bm, gm
    expected = classify(feat, bm, gm, P.states)
    w = placed_world(robot, theta, ball)
    got = m.map(w)
    assert got.dtype == expected.dtype and np.array_equal(got, expected)
    assert np.array_equal(m.ball_memory, bm) and np.array_equal(m.goal_memory, gm)
    # seeded from the true sides: the free-standing poses and a reset of every field
    bm, gm = feat["ball_side"].copy(), feat["goal_side"].copy()
    seeded = classify(feat, bm, gm, P.states)
    assert np.array_equal(m.map_poses(robot, theta, ball), seeded)
    assert np.array_equal(m.reset_and_map(w, np.arange(n)), seeded)
    assert np.array_equal(m.ball_memory, bm) and np.array_equal(m.goal_memory, gm)


def test_map_of_some_fields_equals_map_of_all():
    rng = np.random.default_rng(3)
    n = 64
    w = placed_world(*sample_anywhere(rng, n))
    a, b = GeometricMapper(n), GeometricMapper(n)
    a.reset_and_map(w, np.arange(n)), b.reset_and_map(w, np.arange(n))
    idx = np.array([3, 9, 40])
    assert np.array_equal(a.map(w)[idx], b.map(w, idx))
    assert np.array_equal(a.ball_memory[idx], b.ball_memory[idx])


def test_last_features_are_those_of_the_last_full_map():
    rng = np.random.default_rng(4)
    n = 16
    w = placed_world(*sample_anywhere(rng, n))
    m = GeometricMapper(n)
    assert m.last_features is None
    m.map(w)
    expected = project_features(w.robot_xy, w.robot_theta, w.ball_xy, m.fp, m.cam, m.sp)
    w.place(0, (0.5, 0.5), 0.0, (1.0, 1.0))  # a later placement does not change them
    feat = m.last_features
    assert set(feat) == set(expected)
    for k in expected:
        assert np.array_equal(feat[k], expected[k]), k


@pytest.mark.parametrize("curriculum_stage", [None, 1])
def test_pool_start_states_equal_mapping_the_placed_fields(curriculum_stage):
    """FieldSim maps its pool of starts in bulk; a field placed from it has the state and
    memory that mapping it after placing gives."""
    from core.learning.fieldsim import FieldSim
    from core.learning.lem import state_sets

    n = 300
    sim = FieldSim(n, np.random.default_rng(8))
    mask = None if curriculum_stage is None else state_sets("lem-goal-size")[curriculum_stage - 1]
    for rounds in range(3):  # the second and third draw from the same pool, further on
        idx = np.arange(n) if rounds == 0 else np.arange(rounds, n, 7)
        sim.start_attempts(idx, curriculum_stage or 0, mask)
        fresh = GeometricMapper(n)
        assert np.array_equal(sim.runner.state[idx], fresh.reset_and_map(sim.world, idx))
        assert np.array_equal(sim.mapper.ball_memory[idx], fresh.ball_memory[idx])
        assert np.array_equal(sim.mapper.goal_memory[idx], fresh.goal_memory[idx])
