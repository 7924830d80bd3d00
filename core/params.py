"""Every physical and learning constant of the paper, in one place, each with its source.

"paper 6.1" etc. cite Asada, Noda, Tawaratsumida & Hosoda (1996) by section or equation.
"chosen" marks a value the paper leaves open, with the reason in one line. All are
frozen dataclasses: change them with ``dataclasses.replace`` and pass them in.
"""
from __future__ import annotations

import ast
import inspect
import math
from dataclasses import dataclass, fields
from dataclasses import field as _dc_field


@dataclass(frozen=True)
class FieldParams:
    field_size: float = 3.0
    "Side of the square field, m (paper 6.1)."
    goal_width: float = 0.9
    "Goal width, m; the goal sits at the centre of the top line (paper 6.1)."
    goal_height: float = 0.23
    "Goal height, m (paper 6.1)."
    robot_width: float = 0.31
    "Robot width, m (paper 6.1)."
    robot_length: float = 0.45
    "Robot length, m (paper 6.1)."
    ball_diameter: float = 0.09
    "Ball diameter, m (paper 6.1)."
    max_speed: float = 1.1
    "Maximum translation velocity, m/s: both wheels forward (paper 6.1)."
    max_angular_speed: float = 4.8
    "Maximum angular velocity, rad/s: wheels in opposite directions (paper 6.1)."
    time_step: float = 0.033
    "One action primitive lasts one video frame, s (paper 4 and 6.1: 33 ms)."
    ball_friction: float = 0.8
    "Ball speed multiplied by this each step, the 'viscous friction' (paper 6.1)."
    ball_stop_speed: float = 1e-3
    "chosen: a ball slower than this (m/s) is stopped, so speeds never decay into subnormal floats."
    ball_elasticity: float = 1.0
    "chosen: the kick is an elastic bounce off a robot that does not yield (paper 6.1: ball mass negligible)."
    tile_spacing: float = 16.0
    "chosen: batched fields are tiled this far apart (m) in one pymunk Space so they never touch."
    collision_slop: float = 1e-4
    "chosen: pymunk's default collision slop 0.1 is in the space's units, here 10 cm; contacts must be exact to the mm."

    @property
    def half(self) -> float:
        return self.field_size / 2.0

    @property
    def ball_radius(self) -> float:
        return self.ball_diameter / 2.0

    @property
    def wheel_speed(self) -> float:
        """Rim speed of one wheel driven Forward, m/s: both forward gives max_speed."""
        return self.max_speed

    @property
    def wheel_base(self) -> float:
        """Effective distance T between the wheels (Eqn 9) such that opposite wheels
        give max_angular_speed: omega = 2 u / T (chosen to honour both paper maxima)."""
        return 2.0 * self.wheel_speed / self.max_angular_speed


@dataclass(frozen=True)
class CameraParams:
    fov_deg: float = 36.0
    "Horizontal visual angle, degrees (paper 6.1 and 7b)."
    tilt_deg: float = 0.0
    "Camera mounted horizontally, no tilt (paper 6.1)."
    height: float = 0.10
    "chosen: camera height, m; low enough that a ball touching the bumper stays in view."
    forward_offset: float = 0.0
    "chosen: camera sits over the robot centre, m ahead of it; 0.225 m to the bumper keeps a touching ball visible."
    width: int = 80
    "chosen: image width, px; the paper reduced its image for speed (6.2); 80x60 classifies reliably."
    height_px: int = 60
    "chosen: image height, px (4:3 like NTSC)."
    near: float = 0.02
    "chosen: near clipping distance, m."

    @property
    def focal_px(self) -> float:
        return (self.width / 2.0) / math.tan(math.radians(self.fov_deg) / 2.0)

    @property
    def tan_half_fov(self) -> float:
        return math.tan(math.radians(self.fov_deg) / 2.0)


@dataclass(frozen=True)
class StateParams:
    """Class thresholds of the sub-states (paper 4.1 and Fig 2 name the classes, not the limits)."""

    position_split: float = 1.0 / 3.0
    "chosen: Left/Centre/Right are the thirds of the image (normalised x in [-1, 1])."
    ball_near_px: float = 22.0
    "chosen: ball diameter in px above which the ball is Near (about 0.5 m at 80 px width)."
    ball_far_px: float = 9.0
    "chosen: ball diameter in px below which the ball is Far (about 1.2 m)."
    goal_near_px: float = 28.0
    "chosen: goal image height in px above which the goal is Near (about 1.0 m)."
    goal_far_px: float = 14.0
    "chosen: goal image height in px below which the goal is Far (about 2.0 m)."
    orientation_split: float = 0.12
    "chosen: relative height difference of the goal's two sides beyond which it is Left/Right-oriented."
    min_visible_px: float = 1.0
    "chosen: an object narrower than this many px is not seen."


@dataclass(frozen=True)
class ActionParams:
    max_primitives_per_action: int = 50
    "chosen: an action repeats its primitive until the state changes (paper 4.2), at most this many (1.65 s) so stop-stop ends."
    max_primitives_per_attempt: int = 1000
    "chosen: an attempt is truncated after this many primitives (33 s of play)."


@dataclass(frozen=True)
class LearningParams:
    gamma: float = 0.8
    "Discount factor (paper 4.1c: 0.8)."
    alpha: float = 0.05
    "chosen: learning rate; the paper gives none for the soccer task (0.25 for its grid world, 5.3); a small step averages the aliased, stochastic transitions."
    reward_goal: float = 1.0
    "Reward when the ball is kicked into the goal, 0 otherwise (paper 4.1c)."
    dt: int = 3000
    "LEM check interval in state-change steps (paper 6.1: 3000)."


@dataclass(frozen=True)
class EvalParams:
    approach_max_deg: float = 30.0
    "chosen: Table 2 gives no start set; 'paper' starts keep seen starts within this angle of behind the ball, where our servo1 scores the paper's 72.3% (docs/evaluation.md)."


@dataclass(frozen=True)
class RobotParams:
    eccentric_turn: float = 0.2
    "chosen: std (rad, about 11 deg) of a random turn of the rolling ball's velocity every 33 ms, its off-centre weight (paper 6.2: it 'often moves towards unpredictable directions', the main cause of the real robot's 20-point loss); at this size the real preset costs the learned policy and the two-servo controller 15-25 points (docs/evaluation.md)."
    wheel_mismatch: float = 0.03
    "chosen: relative difference of the right and left wheel radii, R_r = R (1 + m/2), R_l = R (1 - m/2) in Eqn 9 (paper 7a names R_r and R_l apart; a hand-built radio-controlled car)."
    transmitter_persist: float = 0.5
    "chosen: probability that a garbage frame from the transmitter (paper 6.2) is followed by another; the onset is lowered so the share of garbage frames stays the paper preset's (paper 6.2: 'unless this situation continues two or more time steps')."
    delay_frames: int = 2
    "Sensor delay of the real robot in frames (paper 7b-2: 'at least two video frames'); it ran the policy learned without delay."


@dataclass(frozen=True)
class Params:
    field: FieldParams = _dc_field(default_factory=FieldParams)
    camera: CameraParams = _dc_field(default_factory=CameraParams)
    states: StateParams = _dc_field(default_factory=StateParams)
    actions: ActionParams = _dc_field(default_factory=ActionParams)
    learning: LearningParams = _dc_field(default_factory=LearningParams)
    evaluation: EvalParams = _dc_field(default_factory=EvalParams)
    robot: RobotParams = _dc_field(default_factory=RobotParams)


DEFAULT = Params()


def parameter_table(params: Params = DEFAULT) -> list[tuple[str, object, str]]:
    """(name, value, source) for every constant: the README table is made from this."""
    rows = []
    for group in fields(params):
        obj = getattr(params, group.name)
        docs = field_docs(type(obj))
        for f in fields(obj):
            rows.append((f"{group.name}.{f.name}", getattr(obj, f.name), docs.get(f.name, "")))
    return rows


def field_docs(cls) -> dict[str, str]:
    """The string literal after each field of a dataclass: its docstring (the source column)."""

    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body
    docs = {}
    for node, nxt in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant):
            docs[node.target.id] = str(nxt.value.value)
    return docs
