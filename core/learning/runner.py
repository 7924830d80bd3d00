"""The state-change action of paper 4.2: the one action loop.

An *action* repeats one of the 9 primitives (``core.spaces.actions``), one 33 ms video frame
at a time, until the mapped state changes (Section 4.2: the cure for the
state-action deviation problem); a cap ends actions that never change the state
(stop-stop with a resting ball). The number of primitives is reported, never learned from.

``ActionRunner`` runs this on N fields at once: every field has its own action in
flight, all fields advance one primitive per ``step()``, and the fields whose action
ended are reported together.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.params import ActionParams, Params
from core.sim.world import NONE, World
from core.spaces.actions import LEFT_COMMAND, N_ACTIONS, RIGHT_COMMAND

ACTION_MODES = ("state-change", "primitive")
"""What one action is: state-change (paper 4.2: the primitive repeats until the state changes,
at most ``ActionParams.max_primitives_per_action``) or primitive (one 33 ms primitive, the
state-action deviation problem of paper 4.2 / Fig 3)."""


def action_cap(actions: str, params: Params | None = None) -> int:
    """The most primitives one action takes in mode ``actions`` (``ACTION_MODES``): the
    params' cap for state-change actions, 1 for primitive ones. ``action_ends`` stays the one rule."""
    if actions not in ACTION_MODES:
        raise ValueError(f"actions must be one of {', '.join(ACTION_MODES)}")
    return (params or Params()).actions.max_primitives_per_action if actions == "state-change" else 1


def action_ends(new_state, start_state, outcome, action_primitives, attempt_primitives, attempt_cap: int,
                action_cap: int):
    """Paper 4.2, the one place it is written: an action (one primitive repeated) ends when the
    mapped state differs from the state it began in, when the attempt ends (goal or out),
    when the attempt reaches ``attempt_cap`` primitives (truncated), or when the action
    reaches ``action_cap`` primitives (stop-stop before a resting ball never changes the
    state). Works on arrays of fields. Returns (ended, truncated)."""
    truncated = outcome == NONE
    truncated &= attempt_primitives >= attempt_cap
    ended = new_state != start_state
    ended |= outcome != NONE
    ended |= truncated
    ended |= action_primitives >= action_cap
    return ended, truncated


@dataclass
class ActionEnd:
    """Fields whose action ended in one ``step()``, with what the learner needs."""

    idx: np.ndarray          # field indices
    state: np.ndarray        # state when the action began
    action: np.ndarray
    next_state: np.ndarray
    outcome: np.ndarray      # world.NONE / GOAL / OUT
    truncated: np.ndarray    # attempt hit its primitive cap (no goal, not out)
    primitives: np.ndarray   # primitives this action took

    @property
    def terminated(self) -> np.ndarray:
        return self.outcome != NONE

    @property
    def attempt_over(self) -> np.ndarray:
        return self.terminated | self.truncated


class ActionRunner:
    """World + mapper + the repeat-until-the-state-changes action, for N fields
    (``actions="primitive"``: every action one primitive, the paper's Fig 3 ablation)."""

    def __init__(self, world: World, mapper, params: Params | None = None, actions: str = "state-change"):
        self.world = world
        self.mapper = mapper
        self.params = params or Params()
        self.ap: ActionParams = self.params.actions
        self.actions = actions
        self.action_cap = action_cap(actions, self.params)  # per run: the shared Params stay as they are
        n = world.n
        self.n = n
        self.state = np.zeros(n, dtype=np.int64)
        self.action = np.full(n, -1, dtype=np.int64)
        self.start_state = np.zeros(n, dtype=np.int64)
        self.action_primitives = np.zeros(n, dtype=np.int64)
        self.attempt_primitives = np.zeros(n, dtype=np.int64)
        self.attempt_actions = np.zeros(n, dtype=np.int64)
        self.total_primitives = 0
        self.last_outcome = np.zeros(n, dtype=np.int8)
        # Eqn 9 once per action: the robot speeds of each primitive (index 4, SS: standing)
        self._speed, self._turn = world.wheel_velocities(LEFT_COMMAND, RIGHT_COMMAND)

    def place(self, idx, robot_xy, robot_theta, ball_xy, ball_v=None, start=None) -> np.ndarray:
        """Start a new attempt on fields idx at the given poses; returns their states.
        ``start``: (states, memory) the mapper's ``start_states`` gave for these poses,
        to skip mapping them again."""
        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        self.world.place_many(idx, np.atleast_2d(robot_xy), np.atleast_1d(robot_theta), np.atleast_2d(ball_xy),
                              None if ball_v is None else np.atleast_2d(ball_v))
        if start is not None:
            states, memory = start
            self.mapper.set_memory(idx, memory)
            self.state[idx] = states
        elif hasattr(self.mapper, "reset_and_map"):
            self.state[idx] = self.mapper.reset_and_map(self.world, idx)
        else:
            self.mapper.reset(self.world, idx)
            self.state[idx] = self.mapper.map(self.world, idx)
        self.action[idx] = -1
        self.action_primitives[idx] = 0
        self.attempt_primitives[idx] = 0
        self.attempt_actions[idx] = 0
        self.last_outcome[idx] = NONE
        return self.state[idx].copy()

    def begin(self, idx, actions) -> None:
        """Give fields idx a new action each (0..8)."""
        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        actions = np.atleast_1d(np.asarray(actions, dtype=np.int64))
        if np.any((actions < 0) | (actions >= N_ACTIONS)):
            raise ValueError("action out of range 0..8")
        self.action[idx] = actions
        self.start_state[idx] = self.state[idx]
        self.action_primitives[idx] = 0
        self.attempt_actions[idx] += 1

    def step(self) -> ActionEnd:
        """One primitive on every field with an action in flight."""
        active = self.action >= 0
        all_active = bool(active.all())  # the usual case: in training every ended action is followed at once
        if all_active:
            a = self.action
            outcome = self.world.drive(self._speed[a], self._turn[a])
            self.action_primitives += 1
            self.attempt_primitives += 1
            self.total_primitives += self.n
        else:
            a = np.where(active, self.action, 4)  # 4 = SS for idle fields
            frozen_v = self.world.ball_v.copy()
            outcome = self.world.drive(self._speed[a], self._turn[a], active)
            self.world.ball_v[~active] = frozen_v[~active]
            outcome = np.where(active, outcome, NONE).astype(np.int8)
            self.action_primitives += active
            self.attempt_primitives += active
            self.total_primitives += int(active.sum())
        new_state = self.mapper.map(self.world)
        done, truncated = action_ends(new_state, self.start_state, outcome, self.action_primitives,
                                      self.attempt_primitives, self.ap.max_primitives_per_attempt,
                                      self.action_cap)
        if not all_active:
            truncated &= active
            done &= active
        self.state = new_state
        idx = np.flatnonzero(done)
        end = ActionEnd(idx=idx, state=self.start_state[idx], action=self.action[idx],
                        next_state=new_state[idx], outcome=outcome[idx], truncated=truncated[idx],
                        primitives=self.action_primitives[idx])
        self.action[idx] = -1
        self.last_outcome[idx] = end.outcome
        return end

    def run_action(self, idx, actions) -> ActionEnd:
        """Begin actions on fields idx and step until every one of them has ended
        (other fields stand still). Used by the single-field environment."""
        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        self.begin(idx, actions)
        parts = []
        pending = set(int(i) for i in idx)
        while pending:
            end = self.step()
            if len(end.idx):
                parts.append(end)
                pending.difference_update(int(i) for i in end.idx)
        return ActionEnd(*(np.concatenate([getattr(p, f) for p in parts])
                           for f in ("idx", "state", "action", "next_state", "outcome", "truncated", "primitives")))
