"""A reference training loop for students: one field, one process, read top to bottom.

This is what ``core.learning.training.Trainer`` does with ``fields=1, workers=1``, written
as one plain loop over primitives: the world and the geometric mapper give the state,
an action repeats its primitive until the state changes (paper 4.2), Eqn 3 learns from
every action that ended, and Learning from Easy Missions (Eqns 4-8) moves the start set
outwards. Every paper rule is called from its one implementation (the shift rule in
``core.learning.lem``, Eqn 3 in ``core.learning.qlearning``, the end of an action in
``core.learning.runner.action_ends``, starts in ``core.sim.starts``), and the random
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
from core.learning.runner import action_ends
from core.params import Params
from core.perception.factory import make_mapper
from core.sim.starts import sample_anywhere, sample_in_states
from core.sim.world import GOAL, NONE, World
from core.spaces.actions import LEFT_COMMAND, N_ACTIONS, RIGHT_COMMAND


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
    caps = params.actions  # max_primitives_per_attempt, max_primitives_per_action

    # the learner: Q-table (all zero) and the LEM schedule of start sets S_1 .. S_m
    q = new_qtable()
    curriculum = Curriculum(c.curriculum, c.alpha, c.gamma, c.dt, c.stop_after)
    primitives = updates = attempts = goals = 0
    next_check = c.dt  # updates at which the next LEM check falls

    # the environment: one field, its camera's state mapper, the robot speeds of the 9 primitives (Eqn 9)
    world = World(1, params.field)
    mapper = make_mapper("geometric", 1, params)
    speed, turn = world.wheel_velocities(LEFT_COMMAND, RIGHT_COMMAND)
    starts = StartPool(rng, mapper, params)

    def new_attempt() -> int:
        """Place robot and ball at the next start; the state they are seen in."""
        world.place_many([0], *starts.next(curriculum.stage, curriculum.start_mask))
        return int(mapper.reset_and_map(world, [0])[0])  # lost-side memory from the true sides

    # the first attempt: a start in S_1 (or anywhere) and a first action
    s = new_attempt()  # the state the action in flight began in
    a = behaviour(rng, q, s, c.explore_epsilon)
    action_primitives = attempt_primitives = 0

    while primitives < c.steps:
        # one primitive (33 ms): drive, then look (paper 4.2: repeat it until the state changes)
        outcome = int(world.drive(speed[[a]], turn[[a]])[0])
        s_now = int(mapper.map(world)[0])
        primitives += 1
        action_primitives += 1
        attempt_primitives += 1
        ended, truncated = action_ends(s_now, s, outcome, action_primitives, attempt_primitives,
                                       caps.max_primitives_per_attempt, caps.max_primitives_per_action)
        if not ended:
            continue  # same state: the action goes on

        # the action ended: the transition (s, a) -> s_next with its outcome
        s_next = s_now
        terminal = outcome != NONE  # goal or out; a truncated attempt still bootstraps

        # the field moves on before the learner sees the transition (the Trainer's order):
        # a new attempt if this one is over (from the stage in force now), then the next action
        if terminal or truncated:
            attempts += 1
            goals += int(outcome == GOAL)
            s_now = new_attempt()
            attempt_primitives = 0
        a_next = behaviour(rng, q, s_now, c.explore_epsilon)

        # Eqn 3: Q(s,a) <- Q(s,a) + alpha (r + gamma max_a' Q(s',a') - Q(s,a)), no bootstrap at the end
        target = reward(outcome, params) + (0.0 if terminal else c.gamma * q[s_next].max())
        q[s, a] = eqn3(q[s, a], target - q[s, a], c.alpha)
        updates += 1

        # LEM (Eqns 4-8) every dt state-change steps: shift S_i -> S_i+1 once Delta Q < epsilon
        if updates >= next_check:
            next_check += c.dt
            if curriculum.check(q, primitives, updates)["shifted"]:
                # the field starts over from the new set at once, and S_i+1's first window
                # opens now: S_i+1 is judged only on experience from S_i+1
                s_now = new_attempt()
                attempt_primitives = 0
                a_next = behaviour(rng, q, s_now, c.explore_epsilon)
                curriculum.open_window(q)
                next_check = updates + c.dt

        s, a, action_primitives = s_now, a_next, 0

    return {"q": q, "shifts": [dict(shift) for shift in curriculum.shifts], "primitives": primitives,
            "updates": updates, "attempts": attempts, "goals": goals, "stage": curriculum.stage,
            "converged": curriculum.converged, "sum_max_q": float(q.max(axis=1).sum())}


if __name__ == "__main__":
    result = train(TrainConfig(fields=1, workers=1, steps=20_000, dt=200, seed=1))
    print(f"{result['primitives']} primitives, {result['updates']} updates, "
          f"{result['goals']} goals in {result['attempts']} attempts")
    print("shifts at primitive steps:", [s["step"] for s in result["shifts"]])
    print(f"sum of max Q: {result['sum_max_q']:.6f}")
