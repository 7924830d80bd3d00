import math

import numpy as np
import pytest

from core.learning.runner import ActionRunner
from core.params import FieldParams
from core.perception.mapper import GeometricMapper
from core.sim.starts import sample_anywhere
from core.sim.world import GOAL, NONE, OUT, World
from core.spaces.actions import ACTION_LABELS, LEFT_COMMAND, RIGHT_COMMAND

P = FieldParams()


@pytest.mark.parametrize("a", range(9))
def test_each_primitive_moves_as_the_kinematics_say(a):
    w = World(1)
    theta0 = 0.3
    w.place(0, (0.0, 0.0), theta0, (1.2, -1.2))  # ball far out of the way
    w.step([LEFT_COMMAND[a]], [RIGHT_COMMAND[a]])
    vl, vr = LEFT_COMMAND[a] * P.wheel_speed, RIGHT_COMMAND[a] * P.wheel_speed
    v, omega = (vl + vr) / 2, (vr - vl) / P.wheel_base
    dt = P.time_step
    np.testing.assert_allclose(w.robot_xy[0], [v * math.cos(theta0) * dt, v * math.sin(theta0) * dt], atol=1e-12)
    np.testing.assert_allclose(w.robot_theta[0], theta0 + omega * dt, atol=1e-12)


def test_paper_speed_limits():
    w = World(1)
    v, omega = w.wheel_velocities(np.array([1, -1, 1]), np.array([1, 1, -1]))
    assert v[0] == pytest.approx(1.1)          # paper 6.1: 1.1 m/s
    assert omega[1] == pytest.approx(4.8)      # paper 6.1: 4.8 rad/s
    assert omega[2] == pytest.approx(-4.8)


def test_ball_pushed_straight_at_the_goal_scores():
    w = World(1)
    w.place(0, (0.0, -1.0), math.pi / 2, (0.0, 1.2), ball_v=(0.0, 2.5))
    outcomes = [w.step([0], [0])[0] for _ in range(30)]
    assert GOAL in outcomes


def test_ball_beside_the_goal_is_out():
    w = World(1)
    w.place(0, (0.0, -1.0), math.pi / 2, (1.0, 1.2), ball_v=(0.0, 2.5))
    outcomes = [w.step([0], [0])[0] for _ in range(30)]
    assert OUT in outcomes and GOAL not in outcomes


def test_ball_slows_by_08_each_step_and_stops():
    w = World(1)
    w.place(0, (-1.0, -1.0), 0.0, (0.0, 0.0), ball_v=(1.0, 0.0))
    w.step([0], [0])
    assert w.ball_v[0, 0] == pytest.approx(0.8)
    for _ in range(100):
        w.step([0], [0])
    assert w.ball_v[0, 0] == 0.0  # snapped to zero, no subnormal decay


def test_robot_kicks_the_ball_forward_elastically():
    w = World(1)
    w.place(0, (0.0, -1.0), math.pi / 2, (0.0, -1.0 + P.robot_length / 2 + P.ball_radius + 0.01))
    speeds = []
    for _ in range(3):
        w.step([1], [1])
        speeds.append(w.ball_v[0, 1])
    # a body that does not yield hits a massless ball elastically: it leaves at twice the
    # robot's speed, then loses 20% per step (paper 6.1)
    assert max(speeds) == pytest.approx(2 * P.max_speed * P.ball_friction, rel=1e-6)


def test_robot_driving_off_the_field_is_out():
    w = World(1)
    w.place(0, (0.0, 0.0), 0.0, (0.0, 1.0))  # facing +x, the side line
    outs = [w.step([1], [1])[0] for _ in range(60)]
    assert outs[-1] == OUT or OUT in outs
    first = outs.index(OUT)
    assert abs(w.robot_xy[0, 0]) > 1.5 or first < 59


def _rollout(world_n, seeds, n_actions=40):
    """Random starts and random actions per field from per-field generators."""
    world = World(world_n)
    mapper = GeometricMapper(world_n)
    runner = ActionRunner(world, mapper)
    rngs = [np.random.default_rng(s) for s in seeds]
    starts = [sample_anywhere(r, 1) for r in rngs]
    runner.place(np.arange(world_n), np.concatenate([s[0] for s in starts]), np.concatenate([s[1] for s in starts]),
                 np.concatenate([s[2] for s in starts]))
    traj = [[] for _ in range(world_n)]
    done = np.zeros(world_n, bool)
    runner.begin(np.arange(world_n), [r.integers(9) for r in rngs])
    while not done.all():
        end = runner.step()
        for i in range(world_n):
            if not done[i]:
                traj[i].append((world.robot_xy[i].copy(), world.robot_theta[i], world.ball_xy[i].copy(), runner.state[i]))
        for j, i in enumerate(end.idx):
            if done[i]:
                continue
            if end.attempt_over[j] or runner.attempt_actions[i] >= n_actions:
                done[i] = True
                runner.action[i] = -1
            else:
                runner.begin([i], [rngs[i].integers(9)])
    return traj


def test_batched_fields_equal_single_field_runs():
    seeds = [11, 12, 13, 14, 15]
    batched = _rollout(len(seeds), seeds)
    for i, s in enumerate(seeds):
        single = _rollout(1, [s])[0]
        assert len(single) == len(batched[i])
        for (r1, t1, b1, s1), (r2, t2, b2, s2) in zip(single, batched[i]):
            assert s1 == s2
            # the tile offset rounds differently in the last bits only
            np.testing.assert_allclose(r1, r2, atol=1e-9)
            np.testing.assert_allclose(b1, b2, atol=1e-9)
            assert abs(t1 - t2) < 1e-9


def test_stop_stop_ends_at_the_cap():
    w = World(1)
    m = GeometricMapper(1)
    r = ActionRunner(w, m)
    r.place([0], [(0.0, 0.0)], [math.pi / 2], [(0.0, 0.6)])
    end = r.run_action([0], [4])  # SS, ball at rest: the state never changes
    assert ACTION_LABELS[4] == "SS"
    assert end.primitives[0] == r.ap.max_primitives_per_action
    assert end.next_state[0] == end.state[0]


def test_outcomes_follow_the_rule_on_and_around_the_lines():
    """GOAL where the ball crossed the goal line between the posts, else OUT where the
    ball or the robot centre is beyond a line, else NONE; also exactly on the lines."""
    n = 3000
    w = World(n)
    h, g = P.half, P.goal_width / 2.0
    rng = np.random.default_rng(2)
    edges = [h, -h, g, -g, np.nextafter(h, 9.0), np.nextafter(-h, -9.0), np.nextafter(g, 9.0)]
    values = np.concatenate([rng.uniform(-1.7, 1.7, 4 * n), np.repeat(edges, n // 4)])
    robot, ball = rng.choice(values, (n, 2)), rng.choice(values, (n, 2))
    for i in range(n):
        w.place(i, robot[i], 0.0, ball[i])
    goal = (ball[:, 1] > h) & (np.abs(ball[:, 0]) <= g)
    out = (np.abs(ball) > h).any(axis=1) | (np.abs(robot) > h).any(axis=1)
    expected = np.where(goal, GOAL, np.where(out, OUT, NONE))
    got = w.outcomes()
    assert got.dtype == np.int8 and np.array_equal(got, expected)
    assert {NONE, GOAL, OUT} <= set(got.tolist())
