"""A reference training loop for students: one field, one process, read top to bottom.

This is what ``core.learning.training.Trainer`` does with ``fields=1, workers=1``, written
as one plain loop over primitives: the world and the geometric mapper give the state,
an action repeats its primitive until the state changes (paper 4.2), Eqn 3 learns from
every action that ended, and Learning from Easy Missions (Eqns 4-8) moves the start set
outwards. Every paper rule is called from its one implementation (``core.learning.lem``,
``core.learning.qlearning``, ``core.learning.runner``, ``core.sim``), and the random
generator is drawn from in the Trainer's order, so the Q-table is the Trainer's, bit for
bit (tests/test_reference.py). Clarity first, speed second.

Run it:  .venv/bin/python -m core.learning.reference
"""
from __future__ import annotations

import numpy as np

from core.learning.config import TrainConfig
from core.learning.fieldsim import POOL_SIZE
from core.learning.lem import Curriculum
from core.learning.qlearning import eqn3, new_qtable
from core.learning.runner import ActionRunner
from core.params import Params
from core.perception.factory import make_mapper
from core.sim.starts import sample_anywhere, sample_in_states
from core.sim.world import GOAL, NONE, World
from core.spaces.actions import N_ACTIONS


# ---------------------------------------------------------------- environment pieces
class StartPool:
    """Start situations (robot xy, heading, ball xy) for new attempts, drawn ``POOL_SIZE``
    at a time from ``rng`` (as the Trainer draws them): anywhere on the field, or with the
    initial state in the current LEM set S_i. A new pool is drawn when the stage changes
    or the pool is used up."""

    def __init__(self, rng: np.random.Generator, mapper, params: Params):
        self.rng, self.mapper, self.params = rng, mapper, params
        self.pool, self.stage, self.pos = None, None, 0

    def next(self, stage: int, start_mask):
        if self.pool is None or self.stage != stage or self.pos == POOL_SIZE:
            if start_mask is None:  # curriculum "none": the paper's arbitrary start
                self.pool = sample_anywhere(self.rng, POOL_SIZE, self.params)
            else:  # candidates are mapped and kept if their state is in S_i
                self.pool = sample_in_states(self.rng, POOL_SIZE, start_mask, self.mapper, self.params)[:3]
            self.stage, self.pos = stage, 0
        i = self.pos
        self.pos += 1
        robot_xy, theta, ball_xy = (a[i:i + 1] for a in self.pool)
        return robot_xy, theta, ball_xy


def behaviour(rng: np.random.Generator, q: np.ndarray, s: int, explore_epsilon: float) -> int:
    """The next action: random (LEM step 4), or greedy on Q with probability 1 - epsilon."""
    a = int(rng.integers(N_ACTIONS))
    if explore_epsilon < 1.0 and rng.random() >= explore_epsilon:
        a = int(np.argmax(q[s]))
    return a


def reward(outcome: int, params: Params) -> float:
    """r = reward_goal when the ball went into the goal, else 0 (paper 4.1c)."""
    return params.learning.reward_goal if outcome == GOAL else 0.0


# ---------------------------------------------------------------- the loop
def train(config: TrainConfig, params: Params | None = None) -> dict:
    """Q-learning with LEM on one field until ``config.steps`` primitives have been taken."""
    c = config.validate()
    params = params or Params()
    if (c.fields, c.mapper, c.noise, c.delay_frames, c.checkpoint_every) != (1, "geometric", "none", 0, 0):
        raise ValueError("the reference loop runs one field with the geometric mapper, no noise, "
                         "no delay and no checkpoints")
    rng = np.random.default_rng(c.seed)  # the one generator: starts and actions

    # the environment: one field, its camera's state mapper, and the action of paper 4.2
    world = World(1, params.field)
    mapper = make_mapper("geometric", 1, params)
    # ActionRunner (here with one field) repeats the action's primitive, one 33 ms frame
    # per step(), and reports the action as ended when the state changes, when the ball
    # goes in or robot or ball go out, when the attempt reaches
    # params.actions.max_primitives_per_attempt (truncated), or when the action reaches
    # params.actions.max_primitives_per_action (a stop-stop in front of a resting ball)
    runner = ActionRunner(world, mapper, params)
    starts = StartPool(rng, mapper, params)

    # the learner: Q-table (all zero) and the LEM schedule of start sets S_1 .. S_m
    q = new_qtable()
    curriculum = Curriculum(c.curriculum, c.alpha, c.gamma, c.dt, c.stop_after)
    primitives = updates = attempts = goals = 0

    # the first attempt: a start in S_1 (or anywhere) and a first action
    runner.place([0], *starts.next(curriculum.stage, curriculum.start_mask))
    runner.begin([0], [behaviour(rng, q, int(runner.state[0]), c.explore_epsilon)])

    while primitives < c.steps:
        end = runner.step()  # one primitive
        primitives += 1
        if len(end.idx) == 0:
            continue  # the state has not changed yet: the action goes on

        # the action ended: the transition (s, a) -> s' with its outcome
        s, a, s_next = int(end.state[0]), int(end.action[0]), int(end.next_state[0])
        outcome = int(end.outcome[0])
        terminal = outcome != NONE  # goal or out; a truncated attempt still bootstraps

        # the field moves on before the learner sees the transition (the Trainer's order):
        # a new attempt if this one is over (from the stage in force now), then the next action
        if end.attempt_over[0]:
            attempts += 1
            goals += outcome == GOAL
            runner.place([0], *starts.next(curriculum.stage, curriculum.start_mask))
        runner.begin([0], [behaviour(rng, q, int(runner.state[0]), c.explore_epsilon)])

        # Eqn 3: Q(s,a) <- Q(s,a) + alpha (r + gamma max_a' Q(s',a') - Q(s,a)), no bootstrap at the end
        target = reward(outcome, params) + (0.0 if terminal else c.gamma * q[s_next].max())
        q[s, a] = eqn3(q[s, a], target - q[s, a], c.alpha)
        updates += 1

        # LEM (Eqns 4-8) every dt state-change steps: shift S_i -> S_i+1 once Delta Q < epsilon
        if updates % c.dt == 0:
            curriculum.check(q, primitives, updates)

    return {"q": q, "shifts": [dict(shift) for shift in curriculum.shifts], "primitives": primitives,
            "updates": updates, "attempts": attempts, "goals": goals, "stage": curriculum.stage,
            "converged": curriculum.converged, "sum_max_q": float(q.max(axis=1).sum())}


if __name__ == "__main__":
    result = train(TrainConfig(fields=1, workers=1, steps=20_000, dt=200, seed=1))
    print(f"{result['primitives']} primitives, {result['updates']} updates, "
          f"{result['goals']} goals in {result['attempts']} attempts")
    print("shifts at primitive steps:", [s["step"] for s in result["shifts"]])
    print(f"sum of max Q: {result['sum_max_q']:.6f}")
