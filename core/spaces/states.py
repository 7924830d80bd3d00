"""The 319-state set of paper Section 4.1(a).

A state is a pair (ball sub-state, goal sub-state):

* ball: 9 visible sub-states, position Left/Centre/Right x size Near/Middle/Far,
  plus ball-lost-into-left and ball-lost-into-right: 11 in all;
* goal: 27 visible sub-states, position L/C/R x size N/M/F x orientation
  Left-oriented/Front-oriented/Right-oriented, plus goal-lost-into-left and
  goal-lost-into-right: 29 in all.

11 x 29 = 319. Index: ``state = ball * 29 + goal``; ``ball = pos * 3 + size`` for
visible balls (9, 10 = lost left, right); ``goal = pos * 9 + size * 3 + orient``
(27, 28 = lost left, right). Labels follow Table 1: ``(C,F) (C,F,Fo)``; a lost
object is ``D`` with its side, e.g. ``(DL,D) (C,M,Fo)``.
"""
from __future__ import annotations

import numpy as np

POSITIONS = ("L", "C", "R")
SIZES = ("N", "M", "F")
ORIENTATIONS = ("Lo", "Fo", "Ro")

N_BALL = 11
N_GOAL = 29
N_STATES = N_BALL * N_GOAL  # 319, paper 4.1(a)

BALL_LOST_LEFT, BALL_LOST_RIGHT = 9, 10
GOAL_LOST_LEFT, GOAL_LOST_RIGHT = 27, 28

# sub-state component codes; LOST marks a lost object in the component arrays
LEFT, CENTRE, RIGHT = 0, 1, 2
NEAR, MIDDLE, FAR = 0, 1, 2
LEFT_ORIENTED, FRONT_ORIENTED, RIGHT_ORIENTED = 0, 1, 2


def ball_substate(pos, size):
    return np.asarray(pos) * 3 + np.asarray(size)


def goal_substate(pos, size, orient):
    return np.asarray(pos) * 9 + np.asarray(size) * 3 + np.asarray(orient)


def encode(ball, goal):
    """State index from ball (0..10) and goal (0..28) sub-states."""
    ball = np.asarray(ball)
    goal = np.asarray(goal)
    if np.any((ball < 0) | (ball >= N_BALL)) or np.any((goal < 0) | (goal >= N_GOAL)):
        raise ValueError("sub-state out of range")
    return ball * N_GOAL + goal


def decode(state):
    """(ball, goal) sub-states of a state index."""
    state = np.asarray(state)
    if np.any((state < 0) | (state >= N_STATES)):
        raise ValueError(f"state out of range 0..{N_STATES - 1}")
    return state // N_GOAL, state % N_GOAL


def ball_label(ball: int) -> str:
    ball = int(ball)
    if ball == BALL_LOST_LEFT:
        return "(DL,D)"
    if ball == BALL_LOST_RIGHT:
        return "(DR,D)"
    return f"({POSITIONS[ball // 3]},{SIZES[ball % 3]})"


def goal_label(goal: int) -> str:
    goal = int(goal)
    if goal == GOAL_LOST_LEFT:
        return "(DL,D,D)"
    if goal == GOAL_LOST_RIGHT:
        return "(DR,D,D)"
    return f"({POSITIONS[goal // 9]},{SIZES[(goal // 3) % 3]},{ORIENTATIONS[goal % 3]})"


def label(state: int) -> str:
    ball, goal = decode(int(state))
    return f"{ball_label(ball)} {goal_label(goal)}"


LABELS: tuple[str, ...] = tuple(label(s) for s in range(N_STATES))
_LABEL_INDEX = {lab: i for i, lab in enumerate(LABELS)}


def parse_label(text: str) -> int:
    """Inverse of label(): ``"(C,F) (C,F,Fo)"`` -> state index."""
    try:
        return _LABEL_INDEX[" ".join(text.split())]
    except KeyError:
        raise ValueError(f"not a state label: {text!r}") from None


def ball_visible(state):
    return decode(state)[0] < 9


def goal_visible(state):
    return decode(state)[1] < 27


def goal_size_of(state):
    """Goal size code (NEAR/MIDDLE/FAR) of each state, -1 where the goal is lost."""
    g = decode(state)[1]
    return np.where(g < 27, (g // 3) % 3, -1)


def ball_position_of(state):
    """Ball position code (LEFT/CENTRE/RIGHT) of each state, -1 where the ball is lost."""
    b = decode(state)[0]
    return np.where(b < 9, b // 3, -1)


def substate_components(state) -> dict[str, np.ndarray]:
    """The five sub-states of Table 1 (ball pos, size; goal pos, size, orientation), -1 where lost."""
    b, g = decode(state)
    bv, gv = b < 9, g < 27
    return {
        "ball_pos": np.where(bv, b // 3, -1),
        "ball_size": np.where(bv, b % 3, -1),
        "goal_pos": np.where(gv, g // 9, -1),
        "goal_size": np.where(gv, (g // 3) % 3, -1),
        "goal_orient": np.where(gv, g % 3, -1),
    }
