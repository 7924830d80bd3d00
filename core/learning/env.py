"""The Gymnasium environment ``LemSoccer-v0``: one field of paper Section 6.1."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from core.learning.runner import ActionRunner
from core.params import Params
from core.perception.factory import is_noisy, make_mapper, with_robot
from core.perception.mapper import GeometricMapper
from core.sim.robot import robot_model
from core.sim.starts import sample_anywhere
from core.sim.topview import draw_field
from core.sim.world import OUTCOME_NAMES, World
from core.spaces import states as S
from core.spaces.actions import ACTION_LABELS, N_ACTIONS


class LemSoccerEnv(gym.Env):
    """
    ## Description
    A two-wheeled robot with one camera must shoot a ball into a goal (Asada et al.
    1996). The field is 3 m x 3 m; the 0.9 m goal sits at the centre of the top line.
    The robot knows the world only through its camera: the ball's image position and
    size and the goal's image position, size and orientation make its state.

    ## Action Space
    ``Discrete(9)``: a motor command Forward/Stop/Back for each wheel, index
    ``3 * left + right`` with F, S, B = 0, 1, 2 (``0`` = FF, ``4`` = SS, ``8`` = BB).
    One step is one *action*: the primitive is repeated every 33 ms until the
    observed state changes (paper 4.2), or a cap of 50 primitives.

    ## Observation Space
    ``Discrete(319)``: (11 ball sub-states) x (29 goal sub-states), see ``core.spaces.states``;
    ``info["state_label"]`` gives it in the paper's Table 1 notation, e.g. ``(C,F) (C,F,Fo)``.

    ## Starting State
    Robot pose and ball uniform over the field (the paper's start without LEM), or
    given by ``reset(options={"robot": (x, y, theta), "ball": (x, y)})``.

    ## Reward
    1 when the ball is kicked into the goal, 0 otherwise (paper 4.1c).

    ## Episode End
    Terminated on a goal or when the robot or the ball leaves the field
    (``info["outcome"]`` is ``"goal"`` or ``"out"``); truncated after 1000 primitive
    steps (33 s), ``info["outcome"] == "timeout"``.

    ## Arguments
    ``mapper``: ``"geometric"`` (exact pinhole projection) or ``"vision"`` (OpenCV
    camera image, HSV segmentation); ``noise``: ``None``/``"none"`` or ``"paper"``
    (Section 7b); ``delay_frames``: sensor delay in frames; ``robot``: ``"ideal"``,
    ``"real"`` (the real robot of paper 6.2 and 7: camera image, noise with lasting
    transmitter errors, 2 frames of delay, an eccentric ball, unequal wheels) or one of
    those effects alone (``core.sim.robot.ROBOTS``); ``params``: a
    ``core.params.Params``; ``render_mode``: ``"rgb_array"`` draws the field from above.

    ``info`` keys: ``primitive_steps``, ``outcome``, ``state_label``, ``action_label``,
    ``true_state``, ``true_state_label`` (geometric mapper on the same pose),
    ``robot_pose``, ``ball_xy``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, mapper: str = "geometric", noise: str | None = None, delay_frames: int = 0,
                 params: Params | None = None, render_mode: str | None = None, robot: str = "ideal"):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        self.params = params or Params()
        self.render_mode = render_mode
        self.mapper_name = mapper
        self.noise = noise
        self.delay_frames = int(delay_frames)
        self.robot = robot_model(robot, self.params)
        self.observation_space = spaces.Discrete(S.N_STATES)
        self.action_space = spaces.Discrete(N_ACTIONS)
        # the eccentric ball draws from the env's generator once reset() has seeded it
        self.world = World(1, self.params.field, self.robot, np.random.default_rng(0))
        self._make_mapper()
        self.runner = ActionRunner(self.world, self.mapper, self.params)
        self.truth = GeometricMapper(1, self.params.field, self.params.camera, self.params.states)

    def _make_mapper(self, rng=None):
        self.mapper = make_mapper(self.mapper_name, 1, self.params, self.noise, self.delay_frames, rng, self.robot)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.world.rng = self.np_random
        if is_noisy(*with_robot(self.mapper_name, self.noise, self.delay_frames, self.robot)[1:]):
            # the mapper's noise draws from the env's generator: same seed, same run
            self._make_mapper(self.np_random)
            self.runner.mapper = self.mapper
        options = options or {}
        if "robot" in options or "ball" in options:
            robot = options.get("robot")
            ball = options.get("ball")
            if robot is None or ball is None:
                raise ValueError("options need both 'robot' (x, y, theta) and 'ball' (x, y)")
            if len(robot) != 3 or len(ball) != 2:
                raise ValueError("'robot' is (x, y, theta) and 'ball' is (x, y)")
            h = self.params.field.half
            if max(abs(robot[0]), abs(robot[1]), abs(ball[0]), abs(ball[1])) > h:
                raise ValueError(f"robot and ball must be inside the field |x|, |y| <= {h}")
            rxy, th, bxy = np.array([robot[:2]], float), np.array([robot[2]], float), np.array([ball], float)
        else:
            rxy, th, bxy = sample_anywhere(self.np_random, 1, self.params)
        state = self.runner.place([0], rxy, th, bxy)
        self.truth.reset(self.world, [0])
        true_state = int(self.truth.map(self.world)[0])
        self._trail = [tuple(self.world.robot_xy[0])]
        obs = int(state[0])
        return obs, self._info(obs, true_state, 0, None, None)

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(f"action must be in 0..8, got {action!r}")
        end = self.runner.run_action([0], [int(action)])
        true_state = int(self.truth.map(self.world)[0])
        obs = int(end.next_state[0])
        outcome = OUTCOME_NAMES[int(end.outcome[0])]
        truncated = bool(end.truncated[0])
        if truncated:
            outcome = "timeout"
        terminated = bool(end.terminated[0])
        reward = self.params.learning.reward_goal if outcome == "goal" else 0.0
        self._trail.append(tuple(self.world.robot_xy[0]))
        return obs, float(reward), terminated, truncated, self._info(obs, true_state, int(end.primitives[0]),
                                                                      outcome, int(action))

    def _info(self, obs, true_state, prims, outcome, action):
        return {
            "primitive_steps": prims,
            "outcome": outcome,
            "state_label": S.label(obs),
            "action_label": None if action is None else ACTION_LABELS[action],
            "true_state": true_state,
            "true_state_label": S.label(true_state),
            "robot_pose": (float(self.world.robot_xy[0, 0]), float(self.world.robot_xy[0, 1]),
                           float(self.world.robot_theta[0])),
            "ball_xy": (float(self.world.ball_xy[0, 0]), float(self.world.ball_xy[0, 1])),
        }

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return draw_field(self.world.robot_xy[0], self.world.robot_theta[0], self.world.ball_xy[0],
                          self.params, trail=self._trail)

    def close(self):
        pass
