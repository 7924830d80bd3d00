"""The Gymnasium environment ``LemSoccer-v0``: one field of paper Section 6.1."""
from __future__ import annotations

import gymnasium as gym
from gymnasium import spaces

from core.learning.onefield import make_engine
from core.params import Params
from core.sim.robot import robot_model
from core.sim.starts import check_placement, sample_anywhere
from core.sim.topview import draw_field
from core.sim.world import OUTCOME_NAMES
from core.spaces import states as S
from core.spaces.actions import ACTION_LABELS, N_ACTIONS

RESET_OPTIONS = ("robot", "ball")
_LABELS = tuple(S.label(s) for s in range(S.N_STATES))  # S.label of every state, made once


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
    observed state changes (paper 4.2), or a cap of 50 primitives; with
    ``actions="primitive"`` one step is one 33 ms primitive (the state-action deviation
    problem of paper 4.2, Fig 3).

    ## Observation Space
    ``Discrete(319)``: (11 ball sub-states) x (29 goal sub-states), see ``core.spaces.states``;
    ``info["state_label"]`` gives it in the paper's Table 1 notation, e.g. ``(C,F) (C,F,Fo)``.

    ## Starting State
    Robot pose and ball uniform over the field (the paper's start without LEM), or
    given by ``reset(options={"robot": (x, y, theta), "ball": (x, y)})``: both centres
    inside the field (|x|, |y| <= field_size / 2) and the ball clear of the robot's box;
    any other option or placement is a ValueError.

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
    ``core.params.Params``; ``render_mode``: ``"rgb_array"`` draws the field from above;
    ``engine``: ``"scalar"`` (one field in scalar Python, ``core.learning.onefield``) or
    ``"batched"`` (the batched machinery of the training fields on one field: the same
    results, slower; it does not pickle); ``actions``: what one step is,
    ``"state-change"`` (the default, paper 4.2) or ``"primitive"`` (one primitive,
    ``core.learning.runner.ACTION_MODES``; the cap is ``runner.action_cap``).

    ``info`` keys: ``primitive_steps``, ``outcome``, ``state_label``, ``action_label``,
    ``true_state``, ``true_state_label`` (the noise-free geometric mapper on the same
    poses, its lost-side memory following every primitive like the observation's),
    ``robot_pose``, ``ball_xy``.

    The environment copies (``copy.deepcopy``) and pickles; a copy continues exactly like
    the original.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, mapper: str = "geometric", noise: str | None = None, delay_frames: int = 0,
                 params: Params | None = None, render_mode: str | None = None, robot: str = "ideal",
                 engine: str = "scalar", actions: str = "state-change"):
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
        self.actions = actions
        self.engine = make_engine(engine, self.params, self.robot, mapper, noise, self.delay_frames, actions)
        self._trail = []

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        start = self._start(options)
        super().reset(seed=seed)
        self.engine.seed(self.np_random)
        if start is None:
            rxy, th, bxy = sample_anywhere(self.np_random, 1, self.params)
            start = (float(rxy[0, 0]), float(rxy[0, 1]), float(th[0])), (float(bxy[0, 0]), float(bxy[0, 1]))
        (rx, ry, th), ball = start
        obs, true_state = self.engine.place((rx, ry), th, ball)
        robot_pose, ball_xy = self.engine.pose()
        self._trail = [robot_pose[:2]]
        return obs, self._info(obs, true_state, 0, None, None, robot_pose, ball_xy)

    def _start(self, options):
        """The placement ``options`` ask for, ((x, y, theta), (x, y)), or None; ValueError
        for unknown options and impossible placements."""
        if not options:
            return None
        if not isinstance(options, dict):
            raise TypeError(f"options must be a dict, got {type(options).__name__}")
        unknown = sorted(map(str, set(options) - set(RESET_OPTIONS)))
        if unknown:
            raise ValueError(f"unknown reset options {', '.join(unknown)}; the options are 'robot' (x, y, theta) "
                             "and 'ball' (x, y)")
        robot, ball = options.get("robot"), options.get("ball")
        if robot is None or ball is None:
            raise ValueError("options need both 'robot' (x, y, theta) and 'ball' (x, y)")
        try:
            robot, ball = tuple(float(v) for v in robot), tuple(float(v) for v in ball)
        except (TypeError, ValueError):
            raise ValueError("'robot' is (x, y, theta) and 'ball' is (x, y), numbers") from None
        if len(robot) != 3 or len(ball) != 2:
            raise ValueError("'robot' is (x, y, theta) and 'ball' is (x, y)")
        return check_placement(robot, ball, self.params)

    def step(self, action):
        if not (type(action) is int and 0 <= action < N_ACTIONS) and not self.action_space.contains(action):
            raise ValueError(f"action must be in 0..8, got {action!r}")
        end = self.engine.act(int(action))
        outcome = "timeout" if end.truncated else OUTCOME_NAMES[end.outcome]
        terminated = outcome in ("goal", "out")
        reward = self.params.learning.reward_goal if outcome == "goal" else 0.0
        robot_pose, ball_xy = self.engine.pose()
        self._trail.append(robot_pose[:2])
        return end.state, float(reward), terminated, end.truncated, self._info(
            end.state, end.true_state, end.primitives, outcome, int(action), robot_pose, ball_xy)

    def _info(self, obs, true_state, prims, outcome, action, robot_pose, ball_xy):
        return {
            "primitive_steps": prims,
            "outcome": outcome,
            "state_label": _LABELS[obs],
            "action_label": None if action is None else ACTION_LABELS[action],
            "true_state": true_state,
            "true_state_label": _LABELS[true_state],
            "robot_pose": robot_pose,
            "ball_xy": ball_xy,
        }

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        (rx, ry, th), ball_xy = self.engine.pose()
        return draw_field((rx, ry), th, ball_xy, self.params, trail=self._trail)

    def close(self):
        pass
