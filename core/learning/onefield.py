"""The one field of ``LemSoccer-v0``: the state-change action of paper 4.2 on a single field.

Two engines with one interface, ``seed(rng)``, ``place(robot_xy, robot_theta, ball_xy)``,
``act(action)`` and ``pose()``:

* ``ScalarField`` (the environment's): ``core.sim.field.Field`` (pymunk through body
  properties) and ``core.perception.factory.make_field_mapper`` (the geometric mapper in
  scalar Python, or the vision mapper's one-image measurement), with the action rule
  ``core.learning.runner.action_ends``; it pickles and copies, and a copy continues
  exactly like the original;
* ``BatchedField``: the batched machinery built for thousands of fields (``World``,
  ``make_mapper``, ``ActionRunner``) run on one, kept to hold the scalar one to it:
  both give the same states, outcomes and poses, bit for bit (tests/test_field.py).

Both take ``actions`` (``core.learning.runner.ACTION_MODES``): ``"state-change"`` (the
default) or ``"primitive"``, one 33 ms primitive an action, the cap ``runner.action_cap``.
Both also map every primitive with the noise-free geometric mapper (the truth: the
environment's ``info["true_state"]``), so its lost-side memory follows the same frames
as the observation's.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from core.learning.runner import ActionRunner, action_cap, action_ends
from core.params import Params
from core.perception.factory import is_noisy, make_field_mapper, make_mapper, with_robot
from core.perception.mapper import GeometricMapper
from core.perception.scalar import FieldMapper
from core.sim.field import Field
from core.sim.robot import RobotModel
from core.sim.world import World
from core.spaces.actions import LEFT_COMMAND, N_ACTIONS, RIGHT_COMMAND

ENGINES = ("scalar", "batched")


class Step(NamedTuple):
    """What one action on the field gave."""

    state: int          # the mapped state it ended in (the observation)
    true_state: int     # the noise-free geometric mapper's state of the same pose
    outcome: int        # core.sim.world.NONE / GOAL / OUT
    truncated: bool     # the attempt hit its primitive cap (no goal, not out)
    primitives: int     # primitives the action took


def _check_action(action: int) -> int:
    action = int(action)
    if not 0 <= action < N_ACTIONS:
        raise ValueError("action out of range 0..8")
    return action


class ScalarField:
    """One field in scalar Python (see the module docstring)."""

    name = "scalar"

    def __init__(self, params: Params, robot: RobotModel, mapper: str = "geometric", noise=None,
                 delay_frames: int = 0, actions: str = "state-change"):
        self.params = params
        self.ap = params.actions
        self.action_cap = action_cap(actions, params)  # runner.ACTION_MODES: 1 for one-primitive actions
        # the eccentric ball draws from the env's generator once seed() has given it
        self.field = Field(params.field, robot, np.random.default_rng(0))
        self.mapper = make_field_mapper(mapper, params, noise, delay_frames, None, robot)
        # without noise a mapper is a function of the pose (and of its memory, which mapping the
        # same pose again leaves as it is): a pose that did not move keeps its state
        self._pure = self.mapper.noise is None
        # the observation is the truth when it is the noise-free geometric mapper
        exact = self._pure and self.mapper.measure is None
        self.truth = None if exact else FieldMapper(params.field, params.camera, params.states)
        speed, turn = self.field.wheel_velocities(LEFT_COMMAND, RIGHT_COMMAND)  # Eqn 9, as ActionRunner
        self._speed, self._turn = speed.tolist(), turn.tolist()
        self.state = self.true_state = 0
        self.attempt_primitives = 0

    def seed(self, rng: np.random.Generator) -> None:
        """The generator the eccentric ball and the noise draw from from now on."""
        self.field.rng = rng
        if self.mapper.noise is not None:
            self.mapper.noise.rng = rng

    def place(self, robot_xy, robot_theta: float, ball_xy) -> tuple[int, int]:
        """A new attempt at this pose; returns (state, true state)."""
        self.field.place(robot_xy, robot_theta, ball_xy)
        self.state = self.mapper.reset_and_map(self.field)
        self.true_state = self.state if self.truth is None else self.truth.reset_and_map(self.field)
        self.attempt_primitives = 0
        return self.state, self.true_state

    def act(self, action: int) -> Step:
        """One action: its primitive repeated until ``action_ends`` (paper 4.2), at most
        ``action_cap`` primitives (1 with ``actions="primitive"``)."""
        a = _check_action(action)
        start = self.state
        field, mapper, truth, ap, pure = self.field, self.mapper, self.truth, self.ap, self._pure
        v, w = self._speed[a], self._turn[a]
        state, n = start, 0
        while True:
            outcome = field.drive(v, w)
            n += 1
            self.attempt_primitives += 1
            if field.moved:
                state = mapper.map(field)
                if truth is not None:
                    self.true_state = truth.map(field)
            elif not pure:  # the noise draws every frame
                state = mapper.map(field)
            ended, truncated = action_ends(state, start, outcome, n, self.attempt_primitives,
                                           ap.max_primitives_per_attempt, self.action_cap)
            if ended:
                break
        self.state = state
        if truth is None:
            self.true_state = state
        return Step(state, self.true_state, outcome, bool(truncated), n)

    def pose(self) -> tuple[tuple[float, float, float], tuple[float, float]]:
        """((robot x, y, theta), (ball x, y))."""
        f = self.field
        return (f.robot_x, f.robot_y, f.robot_theta), (f.ball_x, f.ball_y)


class BatchedField:
    """One field through the batched machinery (``World``, ``make_mapper``, ``ActionRunner``)."""

    name = "batched"

    def __init__(self, params: Params, robot: RobotModel, mapper: str = "geometric", noise=None,
                 delay_frames: int = 0, actions: str = "state-change"):
        self.params = params
        self.robot = robot
        self.spec = (mapper, noise, delay_frames)
        self.noisy = is_noisy(*with_robot(mapper, noise, delay_frames, robot)[1:])
        self.world = World(1, params.field, robot, np.random.default_rng(0))
        self.mapper = make_mapper(mapper, 1, params, noise, delay_frames, None, robot)
        self.runner = ActionRunner(self.world, self.mapper, params, actions)
        self.truth = GeometricMapper(1, params.field, params.camera, params.states)

    def __getstate__(self):
        raise TypeError("the batched engine holds pymunk.batch buffers and does not pickle; "
                        "the scalar engine (the default) does")

    def seed(self, rng: np.random.Generator) -> None:
        self.world.rng = rng
        if self.noisy:  # the mapper's noise draws from the env's generator: same seed, same run
            mapper, noise, delay = self.spec
            self.mapper = make_mapper(mapper, 1, self.params, noise, delay, rng, self.robot)
            self.runner.mapper = self.mapper

    def place(self, robot_xy, robot_theta: float, ball_xy) -> tuple[int, int]:
        rxy, th, bxy = np.array([robot_xy[:2]], float), np.array([robot_theta], float), np.array([ball_xy], float)
        state = self.runner.place([0], rxy, th, bxy)
        self.truth.reset(self.world, [0])
        return int(state[0]), int(self.truth.map(self.world)[0])

    def act(self, action: int) -> Step:
        runner = self.runner
        runner.begin([0], [_check_action(action)])
        while True:  # ActionRunner.run_action for field 0, the truth mapped every primitive
            end = runner.step()
            true_state = int(self.truth.map(self.world)[0])
            if len(end.idx):
                break
        return Step(int(end.next_state[0]), true_state, int(end.outcome[0]), bool(end.truncated[0]),
                    int(end.primitives[0]))

    def pose(self) -> tuple[tuple[float, float, float], tuple[float, float]]:
        w = self.world
        return ((float(w.robot_xy[0, 0]), float(w.robot_xy[0, 1]), float(w.robot_theta[0])),
                (float(w.ball_xy[0, 0]), float(w.ball_xy[0, 1])))


def make_engine(engine: str, params: Params, robot: RobotModel, mapper: str = "geometric", noise=None,
                delay_frames: int = 0, actions: str = "state-change"):
    """The engine ``engine`` (``ENGINES``); ``actions`` is what one action is
    (``core.learning.runner.ACTION_MODES``), refused with a ValueError when unknown."""
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {', '.join(ENGINES)}")
    action_cap(actions, params)  # an unknown mode is refused before any field is built
    cls = ScalarField if engine == "scalar" else BatchedField
    return cls(params, robot, mapper, noise, delay_frames, actions)
