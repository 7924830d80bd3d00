"""Each controller on hand-placed situations does what its rules say (paper 7a)."""
import math

import numpy as np
import pytest

from core.experiments.controllers import (
    CONTROLLERS,
    FuzzyController,
    LearnedController,
    ServoController,
    ServoParams,
    action_of_wheels,
    fuzzy_action,
    make_controller,
    wheels_of_action,
)
from core.learning.runner import ActionRunner
from core.params import Params
from core.perception.mapper import GeometricMapper
from core.sim.world import World
from core.spaces import states as S
from core.spaces.actions import ACTION_LABELS, N_ACTIONS

UP = math.pi / 2  # robot heading towards the goal


def state_of(ball, goal):
    return int(S.encode(ball, goal))


def ball(pos, size):
    return int(S.ball_substate(pos, size))


def goal(pos, size=S.MIDDLE, orient=S.FRONT_ORIENTED):
    return int(S.goal_substate(pos, size, orient))


def label(a):
    return ACTION_LABELS[int(a)]


# ------------------------------------------------------------------ fuzzy
@pytest.mark.parametrize("ball_sub, goal_sub, expected, rule", [
    (S.BALL_LOST_LEFT, goal(S.CENTRE), "BF", "17-18: ball lost into left -> left-turn"),
    (S.BALL_LOST_RIGHT, goal(S.CENTRE), "FB", "19-20: ball lost into right -> right-turn"),
    (S.BALL_LOST_LEFT, S.GOAL_LOST_RIGHT, "BF", "17-18 whatever the goal"),
    (ball(S.CENTRE, S.NEAR), goal(S.CENTRE), "FF", "3-4: large ball, goal centre -> forward"),
    (ball(S.LEFT, S.NEAR), goal(S.LEFT), "BS", "5-6: goal left -> right-backward"),
    (ball(S.RIGHT, S.NEAR), goal(S.RIGHT), "SB", "7-8: goal right -> left-backward"),
    (ball(S.CENTRE, S.NEAR), S.GOAL_LOST_LEFT, "BS", "10-11: goal lost into left -> right-backward"),
    (ball(S.CENTRE, S.NEAR), S.GOAL_LOST_RIGHT, "SB", "12-13: goal lost into right -> left-backward"),
    (ball(S.LEFT, S.FAR), goal(S.RIGHT), "FF", "14-15: ball not large -> forward"),
    (ball(S.RIGHT, S.MIDDLE), S.GOAL_LOST_LEFT, "FF", "14-15 whatever the goal"),
])
def test_fuzzy_rules(ball_sub, goal_sub, expected, rule):
    s = state_of(ball_sub, goal_sub)
    assert label(fuzzy_action([s])[0]) == expected, rule
    assert label(FuzzyController().choose(np.array([0]), np.array([s]))[0]) == expected


def test_fuzzy_right_backward_swings_the_nose_left_while_backing():
    w = World(1)
    w.place(0, (0.0, 0.0), UP, (1.0, -1.0))
    left, right = wheels_of_action([fuzzy_action([state_of(ball(S.CENTRE, S.NEAR), goal(S.LEFT))])[0]])
    v, omega = w.wheel_velocities(left, right)
    assert v[0] < 0 and omega[0] > 0  # backs away, nose turns left towards the goal on the left


def test_fuzzy_covers_every_state():
    a = fuzzy_action(np.arange(S.N_STATES))
    assert a.shape == (S.N_STATES,) and set(np.unique(a)) == {0, 2, 5, 6, 7}  # FF FB SB BF BS


# ---------------------------------------------------------------- learned
def test_learned_follows_the_argmax_of_a_hand_made_table():
    rng = np.random.default_rng(3)
    best = rng.integers(N_ACTIONS, size=S.N_STATES)
    q = rng.uniform(0.0, 0.5, size=(S.N_STATES, N_ACTIONS))
    q[np.arange(S.N_STATES), best] = 1.0
    c = LearnedController(q)
    assert np.array_equal(c.choose(np.arange(S.N_STATES), np.arange(S.N_STATES)), best)
    s = state_of(ball(S.CENTRE, S.FAR), goal(S.CENTRE))
    runner = ActionRunner(World(1), GeometricMapper(1))
    assert c.act(runner, 0, s) == best[s]


def test_learned_rejects_a_wrong_shape_and_needs_a_table():
    with pytest.raises(ValueError):
        LearnedController(np.zeros((10, 9)))
    with pytest.raises(ValueError):
        make_controller("learned")


def test_learned_loads_a_qtable_file(tmp_path):
    from core.files.qtable import save_qtable

    q = np.zeros((S.N_STATES, N_ACTIONS))
    q[:, 7] = 1.0
    path = str(tmp_path / "q.npz")
    save_qtable(path, q)
    assert np.all(make_controller("learned", qtable=path).choose(np.arange(5), np.arange(5)) == 7)


# ------------------------------------------------------------------ servo
def servo_wheels(two, robot_xy, theta, ball_xy, servo=None):
    w = World(1)
    w.place(0, robot_xy, theta, ball_xy)
    m = GeometricMapper(1)
    m.reset(w, [0])
    s = m.map(w)
    c = ServoController(Params(), servo, two=two)
    c.reset(1)
    left, right = c.wheels(w, m, np.array([0]), s)
    return float(left[0]), float(right[0]), c


@pytest.mark.parametrize("two", [False, True])
def test_servo_turns_towards_the_ball(two):
    # goal straight ahead; ball ahead-left / ahead-right
    l, r, _ = servo_wheels(two, (0.0, -0.5), UP, (-0.35, 0.6))
    assert r > l, "ball on the left: turn left (right wheel faster)"
    l, r, _ = servo_wheels(two, (0.0, -0.5), UP, (0.35, 0.6))
    assert l > r, "ball on the right: turn right"


def test_servo1_lines_ball_and_goal_up():
    # ball dead ahead, goal seen on the left: omega = k (x_g - x_b) / f < 0, turn right
    # to move behind the ball's line to the goal (paper Fig 15)
    l, r, c = servo_wheels(False, (0.6, -0.6), UP, (0.6, 0.2))
    w = World(1)
    w.place(0, (0.6, -0.6), UP, (0.6, 0.2))
    per = c.perceive(w, np.array([0]))
    assert per["goal_seen"][0] and per["goal_b"][0] < 0 and abs(per["ball_b"][0]) < 1e-9
    assert l > r


def test_servo_searches_towards_the_lost_side():
    # ball behind on the left: lost into left -> turn in place, left
    l, r, _ = servo_wheels(False, (0.0, 0.0), UP, (-0.8, -0.8))
    assert l == pytest.approx(-1.0) and r == pytest.approx(1.0)
    l, r, _ = servo_wheels(True, (0.0, 0.0), UP, (0.8, -0.8))
    assert l == pytest.approx(1.0) and r == pytest.approx(-1.0)


def test_servo2_takes_over_when_the_ball_is_between_the_posts():
    # robot below the goal, ball slightly right of the line of sight, inside the goal mouth
    l, r, c = servo_wheels(True, (0.0, -0.5), UP, (0.12, 0.7))
    assert c.mode2[0]
    assert l > r, "second controller centres the ball: turn right"
    _, _, c1 = servo_wheels(True, (0.0, -0.5), UP, (0.9, 0.7))
    assert not c1.mode2[0], "ball outside the goal mouth: first controller"


def test_servo_commands_are_clipped_and_obey_eqn9():
    rng = np.random.default_rng(0)
    from core.sim.starts import sample_anywhere

    n = 200
    robot, theta, ball_xy = sample_anywhere(rng, n)
    w = World(n)
    for i in range(n):
        w.place(i, robot[i], theta[i], ball_xy[i])
    m = GeometricMapper(n)
    m.reset(w, np.arange(n))
    s = m.map(w)
    for sat in ("clip", "scale"):
        c = ServoController(servo=ServoParams(saturation=sat), two=True)
        c.reset(n)
        left, right = c.wheels(w, m, np.arange(n), s)
        assert np.all(np.abs(left) <= 1 + 1e-12) and np.all(np.abs(right) <= 1 + 1e-12)
    # slow gains never saturate: the wheels reproduce (v, omega) exactly through Eqn 9
    c = ServoController(servo=ServoParams(gain_time=1.0), two=False)
    c.reset(n)
    v, omega = c.velocities(w, np.arange(n), s)
    c.reset(n)
    left, right = c.wheels(w, m, np.arange(n), s)
    fp = Params().field
    raw_left = (v - omega * fp.wheel_base / 2) / fp.wheel_speed
    raw_right = (v + omega * fp.wheel_base / 2) / fp.wheel_speed
    ok = (np.abs(raw_left) <= 1) & (np.abs(raw_right) <= 1)
    assert ok.mean() > 0.9
    v2, omega2 = w.wheel_velocities(left, right)
    assert np.allclose(v2[ok], v[ok]) and np.allclose(omega2[ok], omega[ok])


def test_action_of_wheels_rounds_each_wheel():
    assert label(action_of_wheels(np.array([0.9]), np.array([0.2]))[0]) == "FS"
    assert label(action_of_wheels(np.array([-0.7]), np.array([1.0]))[0]) == "BF"
    a = np.arange(N_ACTIONS)
    assert np.array_equal(action_of_wheels(*wheels_of_action(a)), a)


# ---------------------------------------------------------------- factory
def test_make_controller_names():
    q = np.zeros((S.N_STATES, N_ACTIONS))
    for name in CONTROLLERS:
        c = make_controller(name, Params(), qtable=q if name == "learned" else None)
        assert c.name == name
    with pytest.raises(ValueError):
        make_controller("pid")


@pytest.mark.parametrize("policy", ["fuzzy", "servo1", "servo2"])
def test_controllers_drive_a_trace(policy):
    from core.experiments.table1 import trace_attempt

    rows = trace_attempt(seed=1, policy=policy, max_actions=8)
    assert rows and all(r["left"] in "FSB" and r["right"] in "FSB" for r in rows)
