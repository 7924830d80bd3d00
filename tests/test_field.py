"""The scalar one-field path of the physics (core.sim.field.Field) against the batched World:
the same poses, ball speeds, outcomes and generator draws, bit for bit; the outcome rule
``outcome_of`` equal to ``World.outcomes`` on and around the lines; and a copied Field
continuing exactly like the original, contacts and all."""
import copy
import math
import pickle

import numpy as np
import pytest

from core.params import FieldParams
from core.sim.field import Field
from core.sim.robot import robot_model
from core.sim.starts import sample_anywhere
from core.sim.world import GOAL, NONE, OUT, World, outcome_of
from core.spaces.actions import LEFT_COMMAND, RIGHT_COMMAND

P = FieldParams()


def _state(f: Field):
    return (f.robot_x, f.robot_y, f.robot_theta, f.ball_x, f.ball_y, f.ball_vx, f.ball_vy)


def _world_state(w: World):
    return (w.robot_xy[0, 0], w.robot_xy[0, 1], w.robot_theta[0], w.ball_xy[0, 0], w.ball_xy[0, 1],
            w.ball_v[0, 0], w.ball_v[0, 1])


def _bitwise(a, b) -> bool:
    return np.array_equal(np.array(a, float).view(np.int64), np.array(b, float).view(np.int64))


@pytest.mark.parametrize("robot", ["ideal", "eccentric-ball", "wheels", "real"])
def test_a_field_steps_like_world_bit_for_bit(robot):
    """Random primitives held a few steps, half the starts with the ball just ahead (kicks,
    dribbles, balls at rest against the robot, goals and outs)."""
    rm = robot_model(robot)
    w = World(1, None, rm, np.random.default_rng(5))
    f = Field(None, rm, np.random.default_rng(5))
    speed, turn = w.wheel_velocities(LEFT_COMMAND, RIGHT_COMMAND)
    assert _bitwise(speed, f.wheel_velocities(LEFT_COMMAND, RIGHT_COMMAND)[0])
    rng = np.random.default_rng(0)
    outcomes, touched, steps = set(), 0, 0
    for episode in range(60):
        rxy, th, bxy = sample_anywhere(rng, 1)
        if episode % 2:
            d = rng.uniform(0.25, 0.6)
            bxy = rxy + d * np.array([[math.cos(th[0]), math.sin(th[0])]]) + rng.normal(0, 0.05, (1, 2))
            bxy = np.clip(bxy, -1.4, 1.4)
        bv = rng.normal(0.0, 1.0, 2) if episode % 5 == 0 else (0.0, 0.0)
        w.place(0, rxy[0], th[0], bxy[0], bv)
        f.place(rxy[0], th[0], bxy[0], bv)
        for k in range(250):
            if k % 6 == 0:
                a = int(rng.integers(9))
            was = f.ball_vx, f.ball_vy
            o1 = int(w.drive(speed[[a]], turn[[a]])[0])
            o2 = f.drive(float(speed[a]), float(turn[a]))
            assert o1 == o2 and _bitwise(_world_state(w), _state(f)), (episode, k)
            touched += was == (0.0, 0.0) and (f.ball_vx, f.ball_vy) != (0.0, 0.0)  # kicked from rest
            steps += 1
            if o1 != NONE:
                outcomes.add(o1)
                break
    assert w.rng.bit_generator.state == f.rng.bit_generator.state
    assert OUT in outcomes and touched > 10, (outcomes, touched)


def test_a_straight_kick_scores_in_both():
    for sim in (World(1), Field()):
        if isinstance(sim, World):
            sim.place(0, (0.0, -1.0), math.pi / 2, (0.0, 1.2), ball_v=(0.0, 2.5))
            outcomes = [int(sim.step([0], [0])[0]) for _ in range(30)]
        else:
            sim.place((0.0, -1.0), math.pi / 2, (0.0, 1.2), ball_v=(0.0, 2.5))
            outcomes = [sim.step(0, 0) for _ in range(30)]
        assert GOAL in outcomes


def test_outcome_of_equals_world_outcomes_on_and_around_the_lines():
    n = 4000
    w = World(n)
    h, g = P.half, P.goal_width / 2.0
    rng = np.random.default_rng(2)
    edges = [h, -h, g, -g, 0.0, np.nextafter(h, 9.0), np.nextafter(h, -9.0), np.nextafter(-h, -9.0),
             np.nextafter(g, 9.0), np.nextafter(g, -9.0), np.nextafter(-g, -9.0)]
    values = np.concatenate([rng.uniform(-1.7, 1.7, 4 * n), np.repeat(edges, n // 3)])
    robot, ball = rng.choice(values, (n, 2)), rng.choice(values, (n, 2))
    for i in range(n):
        w.place(i, robot[i], 0.0, ball[i])
    expected = w.outcomes()
    got = [outcome_of(*robot[i].tolist(), *ball[i].tolist(), P.half, P.goal_width / 2.0) for i in range(n)]
    assert got == expected.tolist()
    assert {NONE, GOAL, OUT} <= set(got)


def _dribble(f: Field, rng, n):
    """Pushes at a ball just ahead: contacts that end and start again within pymunk's
    persistence of cached contacts (the case a rebuilt Space gets wrong)."""
    out = []
    for _ in range(n):
        out.append((f.drive(1.1 * rng.uniform(0.2, 1.0), rng.uniform(-2.0, 2.0)), _state(f), f.steps))
        if max(abs(f.ball_x), abs(f.ball_y), abs(f.robot_x), abs(f.robot_y)) > 1.3:
            f.place((0.0, -1.0), math.pi / 2 + rng.uniform(-0.3, 0.3), (rng.uniform(-0.1, 0.1), -0.7))
    return out


@pytest.mark.parametrize("robot", ["ideal", "eccentric-ball"])
@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copied_field_continues_exactly_like_the_original(robot, how):
    f = Field(None, robot_model(robot), np.random.default_rng(3))
    f.place((0.0, -1.0), math.pi / 2 + 0.1, (0.02, -0.7))
    rng = np.random.default_rng(1)
    with_log = 0
    for k in range(120):
        g = copy.deepcopy(f) if how == "deepcopy" else pickle.loads(pickle.dumps(f))
        with_log += f._log is not None
        seed = int(rng.integers(1 << 30))
        a = _dribble(f, np.random.default_rng(seed), 25)
        b = _dribble(g, np.random.default_rng(seed), 25)
        assert a == b, k
        assert g.rng is not f.rng and g.rng.bit_generator.state == f.rng.bit_generator.state
        f = g  # go on from the copy
        _dribble(f, rng, int(rng.integers(1, 4)))
    assert with_log > 20  # copies taken while contacts were cached


def test_a_field_that_says_no_contact_is_cached_has_none():
    """The invariant a copy relies on: with no log, pymunk holds no cached contact."""
    f = Field()
    f.place((0.0, -1.0), math.pi / 2 + 0.1, (0.02, -0.7))
    rng = np.random.default_rng(7)
    checked = cached = 0
    for _ in range(3000):
        _dribble(f, rng, 1)
        arbiters = dict(f.space.__getstate__()["special"])["arbiters"]
        cached += bool(arbiters)
        if f._log is None:
            checked += 1
            assert not arbiters
    assert checked > 100 and cached > 100
