"""The action set A of paper 4.1(b): 9 primitives, forward, stop or back for each wheel.

An action primitive sends Forward (+1), Stop (0) or Back (-1) to each of the two
wheel motors: 3 x 3 = 9. Index ``a = 3 * left + right`` with F, S, B = 0, 1, 2, so
``FF`` = 0 and ``BB`` = 8. How a primitive becomes an action (repeated until the state
changes, paper 4.2) is ``core.learning.runner``.
"""
from __future__ import annotations

import numpy as np

MOTOR = ("F", "S", "B")
MOTOR_COMMAND = np.array([1, 0, -1])
N_ACTIONS = 9
LEFT_COMMAND = MOTOR_COMMAND[np.arange(N_ACTIONS) // 3]
RIGHT_COMMAND = MOTOR_COMMAND[np.arange(N_ACTIONS) % 3]
ACTION_LABELS = tuple(MOTOR[a // 3] + MOTOR[a % 3] for a in range(N_ACTIONS))


def action_index(left: str, right: str) -> int:
    """'F','S','B' per wheel -> action index."""
    return MOTOR.index(left) * 3 + MOTOR.index(right)
