"""Learning from Easy Missions (paper 5.2): ordered start sets and the shift rule.

A sub-state axis whose values are roughly ordered towards the goal gives sets
S_1 (easiest) .. S_m. Attempts start from states in the current set S_i, with random
actions (step 4 of the algorithm), until

    Delta Q_t(S_k) = sum_{s in S_k} |max_a Q_t(s,a) - max_a Q_{t-dt}(s,a)|   (Eqn 5)
                   < epsilon = alpha (1 - gamma) / gamma * sum_{s in S_k} max_a Q(s,a)   (Eqns 4, 8)

is checked every dt state-change steps; then i <- i + 1 (``shift_check``, the one
place this rule is written). Two refinements, both needed because Q starts at zero: a
set whose Q is still all zero (nothing reached the goal from it yet) never counts as
converged, and the first check of a run only records the reference values.

Axes (paper 6.1, Figs 8 and 9):

* ``goal-size``: S_1 = goal large (Near), S_2 = medium, S_3 = small, regardless of the
  goal's position and orientation and of the ball's size and position (ball seen);
  S_1 + S_2 + S_3 are the 243 states where both are seen;
* ``ball-position``: S_1 = ball at the centre, S_2 = ball left or right (goal seen).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from core.spaces import states as S

CURRICULA = ("lem-goal-size", "lem-ball-position", "none")
SET_WORDS = {"lem-goal-size": ("goal seen Near", "goal seen Middle", "goal seen Far"),
             "lem-ball-position": ("ball seen at the centre", "ball seen left or right")}
"What sets each curriculum's start sets S_1 .. S_m (``state_sets``) apart, in a few words (every set: ball and goal seen)."


def state_sets(axis: str) -> list[np.ndarray]:
    """The ordered start sets S_1..S_m as boolean masks over the 319 states."""
    all_s = np.arange(S.N_STATES)
    comp = S.substate_components(all_s)
    both = (comp["ball_pos"] >= 0) & (comp["goal_pos"] >= 0)
    if axis in ("goal-size", "lem-goal-size"):
        return [both & (comp["goal_size"] == k) for k in (S.NEAR, S.MIDDLE, S.FAR)]
    if axis in ("ball-position", "lem-ball-position"):
        return [both & (comp["ball_pos"] == S.CENTRE), both & (comp["ball_pos"] != S.CENTRE)]
    raise ValueError(f"unknown LEM axis {axis!r}")


ALL_SEEN = state_sets("goal-size")[0] | state_sets("goal-size")[1] | state_sets("goal-size")[2]


def epsilon(sum_max_q: float, alpha: float, gamma: float) -> float:
    """Eqn 8: epsilon = alpha (1 - gamma) / gamma * sum_{s in S_k} max_a Q(s, a)."""
    return alpha * (1.0 - gamma) / gamma * sum_max_q


def delta_q(maxq_now, maxq_prev) -> float:
    """Eqn 5: sum over the set of |max_a Q_t(s,a) - max_a Q_{t-dt}(s,a)|, from the two max-Q vectors."""
    return float(np.abs(np.asarray(maxq_now, dtype=float) - np.asarray(maxq_prev, dtype=float)).sum())


class ShiftCheck(NamedTuple):
    shift: bool
    delta_q: float
    epsilon: float


def shift_check(maxq_now, maxq_prev, alpha: float, gamma: float) -> ShiftCheck:
    """The shift rule, Eqns 4, 5 and 8, on one set S_k, given max_a Q over its states now
    and dt state-change steps ago (``maxq_prev`` None: the stage's first check, which only
    records). Shift when Delta Q < epsilon (Eqn 4), and only once the set has been reached
    from the goal (sum max Q > 0): with Q all zero, Delta Q = 0 = epsilon would shift at
    once, before anything was learned. The soccer Curriculum and the grid world both call this."""
    now = np.asarray(maxq_now, dtype=float)
    total = float(now.sum())
    eps = epsilon(total, alpha, gamma)
    if maxq_prev is None:
        return ShiftCheck(False, float("nan"), eps)
    dq = delta_q(now, maxq_prev)
    return ShiftCheck(total > 0.0 and dq < eps, dq, eps)


class Curriculum:
    """The LEM schedule (or none). ``stop_after`` j keeps S_j forever (partial knowledge,
    the paper's dotted lines); ``start_mask`` is where attempts start now (None: anywhere)."""

    def __init__(self, name: str = "lem-goal-size", alpha: float = 0.25, gamma: float = 0.8, dt: int = 3000,
                 stop_after: int | None = None):
        if name not in CURRICULA:
            raise ValueError(f"curriculum must be one of {', '.join(CURRICULA)}")
        if dt < 1:
            raise ValueError("dt must be at least 1")
        self.name = name
        self.alpha, self.gamma, self.dt = alpha, gamma, int(dt)
        self.sets = [] if name == "none" else state_sets(name)
        self.m = len(self.sets)
        if stop_after is not None and not (1 <= stop_after <= max(self.m, 1)):
            raise ValueError(f"stop_after must be in 1..{self.m}")
        self.stop_after = stop_after
        self.stage = 1  # i of the algorithm, 1-based
        self.shifts: list[dict] = []
        self.converged = False  # inequality (4) met in the final stage
        self._prev_max: np.ndarray | None = None
        self.last = {"delta_q": float("nan"), "epsilon": float("nan")}

    @property
    def last_stage(self) -> int:
        return self.stop_after or self.m

    @property
    def start_mask(self):
        return None if self.m == 0 else self.sets[self.stage - 1]

    def check(self, q: np.ndarray, step: int, updates: int) -> dict:
        """Called every dt state-change steps: evaluates Eqns 4-8 on the current set and
        shifts if they hold. Returns the record of this check."""
        maxq = q.max(axis=1)
        mask = self.start_mask if self.m else ALL_SEEN
        prev = self._prev_max
        rule = shift_check(maxq[mask], None if prev is None else prev[mask], self.alpha, self.gamma)
        rec = {"step": step, "updates": updates, "stage": self.stage,
               "sum_max_q": float(maxq[ALL_SEEN].sum()), "sum_max_q_stage": float(maxq[mask].sum()),
               "delta_q": rule.delta_q,
               "delta_q_all": float("nan") if prev is None else delta_q(maxq[ALL_SEEN], prev[ALL_SEEN]),
               "epsilon": rule.epsilon, "shifted": False}
        self.last = rec
        self._prev_max = maxq.copy()
        if self.m and rule.shift:
            if self.stage < self.last_stage:
                self.stage += 1
                rec["shifted"] = True
                self.shifts.append({"step": step, "updates": updates, "to_stage": self.stage})
            else:
                self.converged = True
        return rec

    def open_window(self, q: np.ndarray) -> None:
        """The current set's first window starts now: its reference max Q is today's."""
        self._prev_max = q.max(axis=1)

    def state_dict(self) -> dict:
        return {"name": self.name, "stage": self.stage, "shifts": list(self.shifts), "converged": self.converged,
                "prev_max": None if self._prev_max is None else self._prev_max.tolist(),
                "alpha": self.alpha, "gamma": self.gamma, "dt": self.dt, "stop_after": self.stop_after}

    def load_state_dict(self, d: dict) -> None:
        self.stage = int(d["stage"])
        self.shifts = list(d["shifts"])
        self.converged = bool(d["converged"])
        self._prev_max = None if d["prev_max"] is None else np.asarray(d["prev_max"], dtype=float)
