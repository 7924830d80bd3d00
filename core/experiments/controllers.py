"""The controllers the learned policy is compared with (paper 7a, Table 2), and the policy itself.

Every controller drives N fields at once and comes in one of two kinds:

* **action controllers** (``learned``, ``fuzzy``, ``random``) pick one of the 9 actions
  when a state step begins; the evaluation holds it, one 33 ms primitive at a time,
  until the mapped state changes (paper 4.2), exactly like ``ActionRunner``;
* **servo controllers** (``servo1``, ``servo2``) compute continuous wheel commands in
  [-1, 1] (times the wheel's rim speed, ``World.step``) anew at every primitive.

``act(runner, field_index, state) -> action`` is the single-field interface of
``core.experiments.table1``; a servo answers it with its wheel commands rounded to the nearest
of Forward/Stop/Back per wheel.

Servo control (paper 7a, Eqn 9 and Fig 15). The servo reads the scene through the
exact pinhole camera of ``core.perception.mapper`` (the paper: it "assumed a priori knowledge" of
the camera, the ball distance and the wheel base). Bearings are ``x/f`` (image
coordinate over focal length, dimensionless); ``l`` is the depth of the ball along
the optical axis, ``f D / d`` from its image diameter d and known diameter D. The
paper's definition of l as "the distance from the camera to the goal center"
contradicts its own "l_d, the desired distance between the ball and the robot,
zero": we read l as the ball distance.

Units and saturation (chosen; ``ServoParams``). With k_theta = k_l the path's
curvature omega/v = (x_g - x_b)/(f l) does not depend on the time unit of the gains,
only how fast it is driven does. We take the gains per video frame (33 ms), so
omega [rad/s] = 0.3/0.033 x bearing and v [m/s] = 0.3/0.033 x l [m]: the servo then
needs about 56 primitives to a goal, near the paper's 64.3 steps; per second it
would crawl (0.1 m/s at a 0.3 m ball, ~400 primitives to a goal). v and omega are
limited to the paper's maxima (1.1 m/s, 4.8 rad/s, 6.1), turned into wheel rim
speeds by inverting Eqn 9 with equal wheel radii, and each wheel command is
clipped to [-1, 1] (the wheel's top speed). Clipping a saturated forward speed
leaves the turning part, so the robot turns harder than the curvature law alone;
``saturation="scale"`` (both wheels slowed together, curvature kept) is the
alternative, and scores lower (docs/evaluation.md).

Servo 1: omega = k_theta (-x_b + x_g)/f, v = k_l (l - l_d), l_d = 0.
Servo 2: servo 1, plus, when the ball is seen between the goal posts (its line of
sight passes through the goal mouth), omega = theta_dot + k_theta (theta - theta_d),
v = l_dot + k_l (l - l_d), theta = -x_b/f, theta_d = 0. theta_dot and l_dot are the
target's own motion in the line of sight: the frame-to-frame change of theta and l
minus the part the robot's own last command caused (which the servo knows): raw
differences would feed the robot's own turning back with a gain of -1 (measured:
slightly fewer goals).

Neither servo formula says what to do when the ball or the goal is out of view;
we chose: ball not seen -> turn in place towards the side it was lost to (like
fuzzy rules 17-20), at full angular speed; ball seen, goal not seen -> servo 1 with
x_g at the frame edge on the side the goal was lost to (the nearest bearing the
goal can have).

Fuzzy rules (paper 7a, the 20-line program) on the 9 actions, index 3*left+right:
``forward`` = FF; ``right-backward`` = BS (left wheel back, right stopped: the robot
backs away to its right while its nose swings left, towards a goal seen on the
left, so it gets behind the ball's line to the goal; Table 1 rows 19-20, 22-23 take BS in
exactly that situation); ``left-backward`` = SB (the mirror image, Table 1 row 16);
``left-turn`` = BF and ``right-turn`` = FB (turn in place). "ball-size-is-large" is
the Near ball sub-state; the goal's position and lost side are the goal sub-state.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.files.qtable import load_qtable
from core.params import Params
from core.perception.mapper import project_features
from core.spaces import states as S
from core.spaces.actions import (
    LEFT_COMMAND,
    MOTOR,
    N_ACTIONS,
    RIGHT_COMMAND,
    action_index,
)

CONTROLLERS = ("learned", "servo1", "servo2", "fuzzy", "random")

FORWARD = action_index("F", "F")
RIGHT_BACKWARD = action_index("B", "S")
LEFT_BACKWARD = action_index("S", "B")
LEFT_TURN = action_index("B", "F")
RIGHT_TURN = action_index("F", "B")


@dataclass(frozen=True)
class ServoParams:
    k_theta: float = 0.3
    "Angular gain (paper 7a: 0.3)."
    k_l: float = 0.3
    "Distance gain (paper 7a: 0.3)."
    l_d: float = 0.0
    "Desired ball distance, m (paper 7a: zero)."
    theta_d: float = 0.0
    "chosen: desired line of sight to the ball, rad: straight ahead (the paper names theta_d, not its value)."
    gain_time: float = 0.033
    "chosen: the gains are per video frame (33 ms); per second the robot barely moves (module docstring)."
    goal_lost: str = "edge"
    "chosen: x_g while the goal is out of view: 'edge' (frame edge on its lost side) or 'centre' (0: servo on the ball alone)."
    saturation: str = "clip"
    "chosen: 'clip' limits v and omega to the paper's maxima (6.1) and then each wheel to its top speed; 'scale' slows both wheels together, keeping the path's curvature."
    search_turn: float = 1.0
    "chosen: turning speed while the ball is lost, as a fraction of the maximum (the discrete turn actions' speed)."


def wheels_of_action(actions) -> tuple[np.ndarray, np.ndarray]:
    """Wheel commands (-1, 0, +1) of action indices."""
    a = np.asarray(actions, dtype=np.int64)
    return LEFT_COMMAND[a].astype(float), RIGHT_COMMAND[a].astype(float)


def action_of_wheels(left, right) -> np.ndarray:
    """Nearest action to continuous wheel commands (each rounded to F/S/B)."""
    li = 1 - np.clip(np.rint(left), -1, 1).astype(np.int64)  # F (+1) -> 0, S -> 1, B (-1) -> 2
    ri = 1 - np.clip(np.rint(right), -1, 1).astype(np.int64)
    return 3 * li + ri


class Controller:
    """Base: an action controller; subclasses override ``choose`` (or ``wheels``)."""

    name = "controller"
    per_primitive = False
    "True: ``wheels`` is called every primitive; False: ``choose`` when a state step begins."

    def reset(self, n_fields: int, rng: np.random.Generator | None = None) -> None:
        """Start of a batch of n attempts."""
        self.rng = rng if rng is not None else np.random.default_rng(0)

    def choose(self, idx: np.ndarray, states: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def wheels(self, world, mapper, idx: np.ndarray, states: np.ndarray):
        """(left, right) wheel commands in [-1, 1] for fields idx."""
        return wheels_of_action(self.choose(idx, states))

    def act(self, runner, field_index: int, state: int) -> int:
        """One field, one state step (``core.experiments.table1``)."""
        if not hasattr(self, "rng"):
            self.reset(runner.n)
        idx = np.array([field_index])
        if self.per_primitive:
            left, right = self.wheels(runner.world, runner.mapper, idx, np.array([state]))
            return int(action_of_wheels(left, right)[0])
        return int(self.choose(idx, np.array([state]))[0])


class LearnedController(Controller):
    """Greedy on a Q-table: argmax_a Q(s, a); ties go to the lowest index (FF for an unvisited state)."""

    name = "learned"

    def __init__(self, q: np.ndarray):
        q = np.asarray(q, dtype=float)
        if q.shape != (S.N_STATES, N_ACTIONS):
            raise ValueError(f"Q-table must have shape ({S.N_STATES}, {N_ACTIONS}), got {q.shape}")
        self.q = q
        self.policy = np.argmax(q, axis=1)

    def choose(self, idx, states):
        return self.policy[np.asarray(states)]


class RandomController(Controller):
    """A uniformly random action every state step (from the generator given to ``reset``)."""

    name = "random"

    def choose(self, idx, states):
        return self.rng.integers(N_ACTIONS, size=len(np.atleast_1d(idx)))


def fuzzy_action(states) -> np.ndarray:
    """The 20-line rule program of paper 7a, vectorised over states."""
    c = S.substate_components(np.asarray(states))
    ball, goal = S.decode(np.asarray(states))
    ball_seen = c["ball_pos"] >= 0
    large = c["ball_size"] == S.NEAR
    goal_seen = c["goal_pos"] >= 0
    near_ball = np.select(
        [goal_seen & (c["goal_pos"] == S.CENTRE),      # 3-4
         goal_seen & (c["goal_pos"] == S.LEFT),        # 5-6
         goal_seen & (c["goal_pos"] == S.RIGHT),       # 7-8
         ~goal_seen & (goal == S.GOAL_LOST_LEFT)],     # 10-11
        [FORWARD, RIGHT_BACKWARD, LEFT_BACKWARD, RIGHT_BACKWARD],
        LEFT_BACKWARD)                                  # 12-13
    seen = np.where(large, near_ball, FORWARD)          # 14-15: approach the ball
    lost = np.where(ball == S.BALL_LOST_LEFT, LEFT_TURN, RIGHT_TURN)  # 17-20
    return np.where(ball_seen, seen, lost).astype(np.int64)


class FuzzyController(Controller):
    name = "fuzzy"

    def choose(self, idx, states):
        return fuzzy_action(states)


class ServoController(Controller):
    """Servo control with one (``two=False``) or two controllers (paper 7a); see the module docstring."""

    per_primitive = True

    def __init__(self, params: Params | None = None, servo: ServoParams | None = None, two: bool = False):
        self.params = params or Params()
        self.sp = servo or ServoParams()
        self.two = two
        self.name = "servo2" if two else "servo1"
        self.reset(0)

    def reset(self, n_fields, rng=None):
        super().reset(n_fields, rng)
        self.n = n_fields
        self.prev_theta = np.zeros(n_fields)
        self.prev_l = np.zeros(n_fields)
        self.prev_seen = np.zeros(n_fields, dtype=bool)
        self.prev_v = np.zeros(n_fields)
        self.prev_omega = np.zeros(n_fields)
        self.mode2 = np.zeros(n_fields, dtype=bool)  # second controller in charge, last primitive

    def perceive(self, world, idx) -> dict[str, np.ndarray]:
        """Bearings x/f of ball and goal centre, ball depth l, and whether the ball's line
        of sight passes between the goal posts, for fields idx."""
        p = self.params
        fp, cam = p.field, p.camera
        rxy, th, bxy = world.robot_xy[idx], world.robot_theta[idx], world.ball_xy[idx]
        feat = project_features(rxy, th, bxy, fp, cam, p.states)
        k = cam.tan_half_fov  # normalised image x -> x/f
        ball_b = feat["ball_x"] * k
        goal_b = feat["goal_x"] * k
        ball_l = np.where(feat["ball_seen"], cam.focal_px * fp.ball_diameter / np.maximum(feat["ball_d"], 1e-9), 0.0)
        # goal posts in the camera frame: lateral x (right positive) and depth z
        c, s = np.cos(th), np.sin(th)
        cx, cy = rxy[:, 0] + cam.forward_offset * c, rxy[:, 1] + cam.forward_offset * s
        dy = fp.half - cy
        post_b = []
        post_front = []
        for gx in (-fp.goal_width / 2.0, fp.goal_width / 2.0):
            dx = gx - cx
            x, z = dx * s - dy * c, dx * c + dy * s
            post_front.append(z > cam.near)
            post_b.append(x / np.where(z > cam.near, z, 1.0))
        between = (feat["ball_seen"] & feat["goal_seen"] & post_front[0] & post_front[1]
                   & (ball_b >= post_b[0]) & (ball_b <= post_b[1]))
        return {"ball_seen": feat["ball_seen"], "goal_seen": feat["goal_seen"], "ball_b": ball_b,
                "goal_b": goal_b, "l": ball_l, "between": between}

    def velocities(self, world, idx, states):
        """(v [m/s], omega [rad/s]) for fields idx."""
        sp, fp = self.sp, self.params.field
        idx = np.asarray(idx)
        if self.n != world.n:
            self.reset(world.n, getattr(self, "rng", None))
        per = self.perceive(world, idx)
        k_th, k_l = sp.k_theta / sp.gain_time, sp.k_l / sp.gain_time
        ball, goal = S.decode(np.asarray(states))
        edge = self.params.camera.tan_half_fov
        lost_x = np.where(goal == S.GOAL_LOST_LEFT, -edge, edge) if sp.goal_lost == "edge" else 0.0
        x_g = np.where(per["goal_seen"], per["goal_b"], lost_x)
        omega = k_th * (-per["ball_b"] + x_g)
        v = k_l * (per["l"] - sp.l_d)
        if self.two:
            theta = -per["ball_b"]
            l = per["l"]
            dt = fp.time_step
            fresh = self.prev_seen[idx]
            theta_dot = np.where(fresh, (theta - self.prev_theta[idx]) / dt + self.prev_omega[idx], 0.0)
            l_dot = np.where(fresh, (l - self.prev_l[idx]) / dt + self.prev_v[idx], 0.0)
            second = per["between"]
            omega = np.where(second, theta_dot + k_th * (theta - sp.theta_d), omega)
            v = np.where(second, l_dot + k_l * (l - sp.l_d), v)
            self.mode2[idx] = second
            self.prev_theta[idx] = theta
            self.prev_l[idx] = l
        lost = ~per["ball_seen"]
        search = sp.search_turn * fp.max_angular_speed
        omega = np.where(lost, np.where(ball == S.BALL_LOST_LEFT, search, -search), omega)
        v = np.where(lost, 0.0, v)
        self.prev_seen[idx] = per["ball_seen"]
        return v, omega

    def wheels(self, world, mapper, idx, states):
        fp = self.params.field
        v, omega = self.velocities(world, idx, states)
        if self.sp.saturation == "clip":
            v = np.clip(v, -fp.max_speed, fp.max_speed)
            omega = np.clip(omega, -fp.max_angular_speed, fp.max_angular_speed)
        # Eqn 9 inverted, equal radii: rim speeds v -/+ omega T / 2
        half_t = fp.wheel_base / 2.0
        left = (v - omega * half_t) / fp.wheel_speed
        right = (v + omega * half_t) / fp.wheel_speed
        if self.sp.saturation == "clip":
            left, right = np.clip(left, -1.0, 1.0), np.clip(right, -1.0, 1.0)
        else:
            over = np.maximum(np.maximum(np.abs(left), np.abs(right)), 1.0)
            left, right = left / over, right / over
        # what was really sent (after saturation) is what the derivative terms subtract
        self.prev_v[idx], self.prev_omega[idx] = world.wheel_velocities(left, right)
        return left, right


def make_controller(name: str, params: Params | None = None, qtable=None, **options) -> Controller:
    """Controller by name. ``learned`` needs ``qtable``: a (319, 9) array or a .npz path."""
    params = params or Params()
    if name == "learned":
        if qtable is None:
            raise ValueError("the learned controller needs a Q-table (--qtable FILE)")
        if isinstance(qtable, str):

            qtable = load_qtable(qtable)
        return LearnedController(qtable)
    if name in ("servo1", "servo2"):
        return ServoController(params, options.get("servo"), two=name == "servo2")
    if name == "fuzzy":
        return FuzzyController()
    if name == "random":
        return RandomController()
    raise ValueError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")


__all__ = ["CONTROLLERS", "Controller", "FuzzyController", "LearnedController", "RandomController",
           "ServoController", "ServoParams", "action_of_wheels", "fuzzy_action", "make_controller",
           "wheels_of_action", "MOTOR"]
