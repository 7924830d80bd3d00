"""The simulation half of training: N fields, their starts and the behaviour policy.

``FieldSim.step`` advances every field one primitive, starts a new attempt wherever one
ended (from the current LEM set, or anywhere) and picks the next action wherever an
action ended (random, or epsilon-greedy on a given Q-table). It does not learn: the
learner (core/learning/training.py) takes the returned ``ActionEnd``. With a random behaviour
policy the simulation never reads Q, so several ``FieldSim`` can run in separate
processes (core/learning/parallel.py) while one learner applies their transitions in order.
"""
from __future__ import annotations

import numpy as np

from core.learning.runner import ActionRunner
from core.params import Params
from core.perception.factory import make_mapper
from core.sim.robot import robot_model
from core.sim.starts import sample_anywhere, sample_in_states
from core.sim.world import GOAL, NONE, OUT, World
from core.spaces.actions import N_ACTIONS

POOL_SIZE = 2048
_NO_CODES = np.zeros(0, dtype=np.int8)
_ATTEMPT_CODE = np.zeros(3, dtype=np.int8)  # attempt code by outcome: 1 goal, 2 out, 3 timeout (no outcome)
_ATTEMPT_CODE[[GOAL, OUT, NONE]] = 1, 2, 3


class FieldSim:
    def __init__(self, n_fields: int, rng: np.random.Generator, params: Params | None = None,
                 mapper: str = "geometric", noise: str = "none", delay_frames: int = 0,
                 noise_rng: np.random.Generator | None = None, robot: str = "ideal",
                 actions: str = "state-change"):
        self.params = params or Params()
        self.n = n_fields
        self.rng = rng
        self.robot = robot_model(robot, self.params)  # the real robot's effects (core.sim.robot)
        self.world = World(n_fields, self.params.field, self.robot, self.rng)
        self.mapper = make_mapper(mapper, n_fields, self.params, noise, delay_frames, noise_rng, self.robot)
        self.start_mapper = make_mapper("geometric", 1, self.params)
        self.runner = ActionRunner(self.world, self.mapper, self.params, actions)
        self._pool, self._pool_key, self._pool_pos = None, None, 0
        # the states and memories of the pool's starts, mapped with the pool (plain geometric
        # mapper only: noise and vision map every start as it is placed)
        self._pool_starts = None  # (pool they belong to, states, memory)

    def draw_starts(self, n: int, key, start_mask):
        """n start situations from a pool drawn in bulk for ``key`` (the LEM stage); the pool
        is thrown away when the key changes. start_mask None: anywhere on the field."""
        if self._pool is None or self._pool_key != key or self._pool_pos + n > len(self._pool[0]):
            size = max(n, POOL_SIZE)
            if start_mask is None:
                self._pool = sample_anywhere(self.rng, size, self.params)
            else:
                self._pool = sample_in_states(self.rng, size, start_mask, self.start_mapper, self.params)[:3]
            self._pool_key, self._pool_pos = key, 0
        i = self._pool_pos
        self._pool_pos += n
        return tuple(a[i:i + n] for a in self._pool)

    def start_attempts(self, idx, key, start_mask, q=None, eps: float = 1.0) -> None:
        self.place_starts(idx, key, start_mask)
        self.choose(idx, q, eps)

    def place_starts(self, idx, key, start_mask) -> None:
        """Place fields idx at the next starts of the pool."""
        robot, theta, ball = self.draw_starts(len(idx), key, start_mask)
        start = None
        if hasattr(self.mapper, "start_states"):
            pool = self._pool
            if self._pool_starts is None or self._pool_starts[0] is not pool:
                self._pool_starts = (pool, *self.mapper.start_states(*pool))
            i = self._pool_pos - len(idx)
            start = (self._pool_starts[1][i:i + len(idx)], self._pool_starts[2][:, i:i + len(idx)])
        self.runner.place(idx, robot, theta, ball, start=start)

    def choose(self, idx, q=None, eps: float = 1.0) -> None:
        self.runner.begin(idx, self.behaviour(idx, q, eps))

    def behaviour(self, idx, q=None, eps: float = 1.0) -> np.ndarray:
        """The next action of fields idx: random, or greedy on q with probability 1 - eps."""
        a = self.rng.integers(N_ACTIONS, size=len(idx))
        if eps < 1.0 and q is not None:
            greedy = self.rng.random(len(idx)) >= eps
            if greedy.any():
                a[greedy] = np.argmax(q[self.runner.state[idx[greedy]]], axis=1)
        return a

    def step(self, key, start_mask, q=None, eps: float = 1.0):
        """One primitive everywhere. Returns (ActionEnd, attempt outcome codes) where codes
        are 1 goal, 2 out, 3 timeout for the attempts that ended."""
        end = self.runner.step()
        codes = _NO_CODES
        if len(end.idx):
            over = end.attempt_over
            if over.any():
                codes = _ATTEMPT_CODE[end.outcome[over]]
                starting, cont = end.idx[over], end.idx[~over]
                self.place_starts(starting, key, start_mask)
                # the generator is drawn from as choose(starting), choose(cont) would
                actions = [self.behaviour(starting, q, eps)]
                if len(cont):
                    actions.append(self.behaviour(cont, q, eps))
                self.runner.begin(np.concatenate([starting, cont]), np.concatenate(actions))
            else:
                self.choose(end.idx, q, eps)
        return end, codes
