"""``LemSoccer-v0`` as a native Gymnasium vector environment: N fields in one process.

``gym.make_vec("LemSoccer-v0", num_envs=N)`` builds ``LemSoccerVectorEnv`` (the spec's
``vector_entry_point``; ``vectorization_mode="sync"`` still wraps N single envs). Sub-env i
is the single environment seeded with seed + i, exactly: the same start draws, noise draws
and physics (core/learning/vector_fields.py), so under the same actions its observations,
rewards, ends and infos are those of ``gym.make("LemSoccer-v0")`` reset with seed + i.

One ``step`` gives every sub-env one action (paper 4.2: a primitive repeated until the state
changes; ``actions="primitive"``: one primitive) and returns when all of them have ended; a field whose action ended early stands
still, unstepped, as a single env between two actions. Autoreset follows Gymnasium's
``AutoresetMode`` (``metadata["autoreset_mode"]``): ``NEXT_STEP`` by default (a sub-env that
ended is reset by the next ``step``, which ignores its action and returns reward 0),
``SAME_STEP`` (reset at once, ``info["final_obs"]``/``info["final_info"]`` hold the end) or
``DISABLED`` (``reset(options={"reset_mask": mask})``). Infos are Gymnasium's dict of arrays
with ``_key`` masks, as ``SyncVectorEnv`` gathers them.
"""
from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from core.learning.env import RESET_OPTIONS
from core.learning.runner import action_cap
from core.learning.vector_fields import (
    BatchMapping,
    FieldMapping,
    SoloFields,
    SoloRunner,
)
from core.params import Params
from core.perception.factory import is_noisy, make_mapper, mapper_class_name, with_robot
from core.perception.mapper import GeometricMapper
from core.sim.robot import robot_model
from core.sim.starts import check_placement, sample_anywhere
from core.sim.topview import draw_field
from core.sim.world import GOAL, NONE
from core.spaces import states as S
from core.spaces.actions import ACTION_LABELS, N_ACTIONS

_LABELS = np.array(S.LABELS, dtype=object)
_ACTION_LABELS = np.array(ACTION_LABELS, dtype=object)
_OUTCOMES = np.array([None, "goal", "out"], dtype=object)  # by world outcome code
_INT_KEYS = ("primitive_steps", "true_state")
SINGLE_ENV_ENGINES = ("scalar", "batched")  # LemSoccerEnv(engine=...): the same results either way


def _tuples(*cols) -> np.ndarray:
    """Object array of tuples of Python floats (the single env's ``robot_pose``, ``ball_xy``)."""
    return np.fromiter(zip(*(c.tolist() for c in cols)), dtype=object, count=len(cols[0]))


class LemSoccerVectorEnv(VectorEnv):
    """``num_envs`` fields of ``LemSoccer-v0`` (same arguments: ``mapper``, ``noise``,
    ``delay_frames``, ``params``, ``render_mode``, ``robot``, ``actions``; ``engine``, the single env's
    choice of two engines with the same results, is accepted and changes nothing), plus
    ``autoreset_mode`` and ``max_episode_steps`` (as ``gym.make``'s TimeLimit: truncated
    after that many steps).

    The plain geometric mapper maps all fields in one batch; a noisy or camera-image mapper is
    one per field, drawing from that sub-env's generator as the single env's does (slower)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, mapper: str = "geometric", noise: str | None = None, delay_frames: int = 0,
                 params: Params | None = None, render_mode: str | None = None, robot: str = "ideal",
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP, max_episode_steps: int | None = None,
                 engine: str | None = None, actions: str = "state-change"):
        if engine is not None and engine not in SINGLE_ENV_ENGINES:
            raise ValueError(f"engine must be one of {', '.join(SINGLE_ENV_ENGINES)}")
        action_cap(actions, params)  # an unknown action mode is refused, naming runner.ACTION_MODES
        if int(num_envs) < 1:
            raise ValueError("num_envs must be at least 1")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        if max_episode_steps is not None and int(max_episode_steps) < 1:
            raise ValueError("max_episode_steps must be at least 1")
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.num_envs = n = int(num_envs)
        self.render_mode = render_mode
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.params = params or Params()
        self.robot = robot_model(robot, self.params)
        self.single_observation_space = spaces.Discrete(S.N_STATES)
        self.single_action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)

        self.fields = SoloFields(n, self.params, self.robot)
        self._noisy = is_noisy(*with_robot(mapper, noise, delay_frames, self.robot)[1:])
        p = self.params
        exact = mapper_class_name(mapper, noise, delay_frames, self.robot) == "GeometricMapper"
        if exact:  # the observation is the truth (and make_mapper raises for an unknown mapper)
            self._mapping = BatchMapping(make_mapper(mapper, n, p, noise, delay_frames, None, self.robot), self.fields)
        else:
            self._mapping = FieldMapping(lambda rng: make_mapper(mapper, 1, p, noise, delay_frames, rng, self.robot),
                                         self.fields)
        truth = None if exact else GeometricMapper(n, p.field, p.camera, p.states)
        self.actions = actions
        self.runner = SoloRunner(self.fields, self._mapping, p, truth, actions)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._seeds: list[int | None] = [None] * n
        self._obs = np.zeros(n, dtype=np.int64)
        self._started = np.zeros(n, dtype=bool)
        self._autoreset = np.zeros(n, dtype=bool)  # ended at the last step
        self._elapsed = np.zeros(n, dtype=np.int64)  # steps of the running episode (max_episode_steps)
        self._trails: list[list] = [[] for _ in range(n)]

    # ------------------------------------------------------------------ seeding
    @property
    def np_random(self) -> tuple[np.random.Generator, ...]:
        """Each sub-env's generator (its start poses, noise and eccentric ball draw from it)."""
        for i, rng in enumerate(self._rngs):
            if rng is None:
                self._rngs[i], self._seeds[i] = seeding.np_random()
        return tuple(self._rngs)

    @property
    def np_random_seed(self) -> tuple[int, ...]:
        """Each sub-env's seed (``seeding.np_random``'s)."""
        _ = self.np_random  # draws a seed for a sub-env never seeded
        return tuple(self._seeds)

    # -------------------------------------------------------------------- reset
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        """Reset every sub-env (or those of ``options["reset_mask"]``); sub-env i is seeded
        with ``seed + i`` (an int), ``seed[i]`` (a list) or keeps its generator (None).
        ``options`` ``robot`` (x, y, theta) and ``ball`` (x, y) place every reset field there;
        arrays of shape (num_envs, 3) and (num_envs, 2) place each its own."""
        n = self.num_envs
        if seed is None:
            seeds = [None] * n
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"a list of seeds needs num_envs={n} entries, got {len(seeds)}")
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options must be a dict, got {type(options).__name__}")
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is None:
            idx = np.arange(n)
        else:
            if not isinstance(mask, np.ndarray) or mask.shape != (n,) or mask.dtype != np.bool_:
                raise ValueError(f"options['reset_mask'] must be a bool numpy array of shape ({n},)")
            if not mask.any():
                raise ValueError("options['reset_mask'] must reset at least one sub-env")
            idx = np.flatnonzero(mask)
        placement = self._placement(options, idx)
        for i in idx.tolist():
            if seeds[i] is not None or self._rngs[i] is None:
                self._rngs[i], self._seeds[i] = seeding.np_random(seeds[i])
        states, true = self._start(idx, placement)
        self._started[idx] = True
        self._autoreset[idx] = False
        self._obs[idx] = states
        return self._obs.copy(), self._info(idx, *self._reset_columns(idx, states, true))

    def _placement(self, options: dict, idx: np.ndarray):
        """(robot_xy, theta, ball_xy) rows for fields idx from options, checked as the single env
        checks them: both given, inside the field, finite, the ball clear of the robot's box."""
        unknown = sorted(map(str, set(options) - set(RESET_OPTIONS)))
        if unknown:
            raise ValueError(f"unknown reset options {', '.join(unknown)}; the options are 'robot' (x, y, theta), "
                             "'ball' (x, y) and 'reset_mask'")
        if not options:
            return None
        robot, ball = options.get("robot"), options.get("ball")
        if robot is None or ball is None:
            raise ValueError("options need both 'robot' (x, y, theta) and 'ball' (x, y)")
        n = self.num_envs
        try:
            robot, ball = np.asarray(robot, dtype=float), np.asarray(ball, dtype=float)
        except (TypeError, ValueError):
            raise ValueError("'robot' is (x, y, theta) and 'ball' is (x, y), numbers") from None
        if robot.shape not in ((3,), (n, 3)) or ball.shape not in ((2,), (n, 2)):
            raise ValueError(f"'robot' is (x, y, theta) and 'ball' is (x, y), or arrays of {n} of them")
        robot, ball = np.broadcast_to(robot, (n, 3))[idx], np.broadcast_to(ball, (n, 2))[idx]
        for i, r, b in zip(idx.tolist(), robot.tolist(), ball.tolist()):
            try:
                check_placement(r, b, self.params)  # the single env's rule
            except ValueError as exc:
                raise ValueError(f"sub-env {i}: {exc}") from None
        return robot[:, :2], robot[:, 2], ball

    def _start(self, idx: np.ndarray, placement=None):
        """New attempts on fields idx, drawn as the single env's reset draws; (states, true states)."""
        f = self.fields
        for j, i in enumerate(idx.tolist()):
            rng = self._rngs[i]
            f.rngs[i] = rng
            if self._noisy:  # the single env builds its noisy mapper anew on its generator at each reset
                self._mapping.renew(i, rng)
            if placement is None:
                robot, theta, ball = sample_anywhere(rng, 1, self.params)
                f.place(i, robot[0], theta[0], ball[0])
            else:
                f.place(i, placement[0][j], placement[1][j], placement[2][j])
        states, true = self.runner.place(idx)
        self._elapsed[idx] = 0
        if self.render_mode is not None:
            for i in idx.tolist():
                self._trails[i] = [tuple(f.robot_xy[i])]
        return states, true

    def _reset_columns(self, idx, states, true):
        k = len(idx)
        return np.zeros(k, dtype=np.int64), np.full(k, None, dtype=object), np.full(k, None, dtype=object), states, true

    # --------------------------------------------------------------------- step
    def step(self, actions):
        n = self.num_envs
        if not self._started.all():
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions)
        if actions.shape != (n,) or actions.dtype.kind not in "iu":
            raise ValueError(f"actions must be {n} integers in 0..8, got {actions!r}")
        if self.autoreset_mode == AutoresetMode.DISABLED and self._autoreset.any():
            raise RuntimeError(f"sub-envs {np.flatnonzero(self._autoreset).tolist()} ended: reset them with "
                               "reset(options={'reset_mask': mask}) (autoreset_mode DISABLED)")
        resetting = self._autoreset if self.autoreset_mode == AutoresetMode.NEXT_STEP else np.zeros(n, dtype=bool)
        run = np.flatnonzero(~resetting)
        acts = actions[run].astype(np.int64)
        if np.any((acts < 0) | (acts >= N_ACTIONS)):
            raise ValueError(f"action must be in 0..8, got {actions[run][(acts < 0) | (acts >= N_ACTIONS)][0]!r}")

        next_state, true_run, outcome, truncated, prims = self.runner.run(run, acts)
        self._elapsed[run] += 1
        if self.max_episode_steps is not None:
            timed_out = truncated | (self._elapsed[run] >= self.max_episode_steps)
        else:
            timed_out = truncated
        obs, true = self._obs, np.zeros(n, dtype=np.int64)
        obs[run], true[run] = next_state, true_run
        rewards, terms, truncs = np.zeros(n), np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
        rewards[run] = np.where(outcome == GOAL, self.params.learning.reward_goal, 0.0)
        terms[run] = outcome != NONE
        truncs[run] = timed_out
        cols = [np.zeros(n, dtype=np.int64), np.full(n, None, dtype=object), np.full(n, None, dtype=object)]
        cols[0][run] = prims
        names = _OUTCOMES[outcome]
        names[truncated] = "timeout"
        cols[1][run] = names
        cols[2][run] = _ACTION_LABELS[acts]
        if self.render_mode is not None:
            for i in run.tolist():
                self._trails[i].append(tuple(self.fields.robot_xy[i]))

        infos = {}
        restart = np.flatnonzero(resetting)
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            restart = np.flatnonzero(terms | truncs)
            if len(restart):
                final_obs = np.full(n, None, dtype=object)
                final_obs[restart] = obs[restart].tolist()
                infos["final_obs"], infos["_final_obs"] = final_obs, self._mask(restart)
                infos["final_info"] = self._info(restart, *(c[restart] for c in cols), obs[restart], true[restart])
                infos["_final_info"] = self._mask(restart)
        if len(restart):
            states, true_r = self._start(restart)
            obs[restart], true[restart] = states, true_r
            for c, v in zip(cols, self._reset_columns(restart, states, true_r)):
                c[restart] = v
        self._autoreset = terms | truncs
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            self._autoreset[:] = False
        infos.update(self._info(np.arange(n), *cols, obs, true))
        return obs.copy(), rewards, terms, truncs, infos

    # -------------------------------------------------------------------- infos
    def _mask(self, idx) -> np.ndarray:
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[idx] = True
        return mask

    def _info(self, idx, prims, outcome, action, obs, true) -> dict:
        """The single env's info keys for fields idx (columns aligned with idx), gathered as
        ``VectorEnv._add_info`` gathers them: int keys in int arrays, the others in object
        arrays (None where a sub-env has no entry), each with its ``_key`` mask."""
        f = self.fields
        values = {
            "primitive_steps": prims,
            "outcome": outcome,
            "state_label": _LABELS[obs],
            "action_label": action,
            "true_state": true,
            "true_state_label": _LABELS[true],
            "robot_pose": _tuples(f.robot_xy[idx, 0], f.robot_xy[idx, 1], f.robot_theta[idx]),
            "ball_xy": _tuples(f.ball_xy[idx, 0], f.ball_xy[idx, 1]),
        }
        n, mask, whole = self.num_envs, self._mask(idx), len(idx) == self.num_envs
        info = {}
        for key, v in values.items():
            if not whole:
                full = np.zeros(n, dtype=np.int64) if key in _INT_KEYS else np.full(n, None, dtype=object)
                full[idx] = v
                v = full
            info[key], info["_" + key] = np.asarray(v, dtype=np.int64) if key in _INT_KEYS else v, mask.copy()
        return info

    # ------------------------------------------------------------------- render
    def render(self):
        """A top view of each field (``render_mode="rgb_array"``), as ``SyncVectorEnv`` a tuple."""
        if self.render_mode != "rgb_array":
            return tuple(None for _ in range(self.num_envs))
        f = self.fields
        return tuple(draw_field(f.robot_xy[i], f.robot_theta[i], f.ball_xy[i], self.params, trail=self._trails[i])
                     for i in range(self.num_envs))

    def close_extras(self, **kwargs):
        self.fields = self.runner = self._mapping = None
