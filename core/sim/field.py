"""One field of paper Section 6.1 in pymunk, in scalar Python: ``World`` for a single field.

``World`` tiles N fields in one Space and moves their velocities and poses through
``pymunk.batch`` buffers with numpy; for one field every one of those calls is a
length-1 array operation, which costs more than the physics. ``Field`` is the same
field stepped through pymunk's body properties with floats: the same bodies and shapes
(added in the same order), the same slop, iterations and elasticity, the same
``wheel_velocities`` (Eqn 9) and ``outcome_of`` rule, the ball's speed times
``ball_friction`` after every step and stopped below ``ball_stop_speed``, and the real
robot's eccentric ball turned by one normal draw a step from the same generator, as
``World.drive`` draws it. Field coordinates are World's (its field 0 sits at the origin),
so a Field and ``World(1)`` driven alike stay equal bit for bit
(tests/test_field.py).

A Field pickles and copies (``copy.deepcopy``), and a copy continues exactly like the
original. pymunk caches the contacts of the last ``collision_persistence`` steps (their
impulses warm-start the next contact), and neither a Space rebuilt from the poses nor
pymunk's own pickling of a Space brings them back as they were (a restored contact that
had ended is taken for a running one). So a Field keeps, from the last moment no contact
could be cached (ball and robot apart for more than ``collision_persistence`` steps), that
moment's plain state and a log of what it was driven and placed with since; a copy is a
new Field put in that state and driven through the log, and arrives with the same
contacts cached (tests/test_field.py copies a field at every step of a dribble).
"""
from __future__ import annotations

import math

import numpy as np
import pymunk

from core.params import FieldParams
from core.sim.robot import RobotModel
from core.sim.world import outcome_of, wheel_velocities

CONTACT_MARGIN = 0.01
"chosen: m; a ball this far from the robot's box counts as maybe touching it (a copy's log starts)."


class Field:
    """One soccer field stepped in scalar Python. Poses are plain floats: ``robot_x``,
    ``robot_y``, ``robot_theta`` (with its ``cos`` and ``sin``), ``ball_x``, ``ball_y``,
    ``ball_vx``, ``ball_vy`` (the speed the next step starts the ball with)."""

    def __init__(self, params: FieldParams | None = None, robot: RobotModel | None = None,
                 rng: np.random.Generator | None = None):
        """``robot``: the real robot's physical effects (core.sim.robot; None: ideal), whose
        random ball turns draw from ``rng``."""
        self.p = p = params or FieldParams()
        self.robot = robot or RobotModel()
        if self.robot.eccentric_turn and rng is None:
            raise ValueError("an eccentric ball needs a random generator (rng)")
        self.rng = rng
        self.space = space = pymunk.Space()
        space.collision_slop = p.collision_slop
        space.iterations = 10
        hl, hw = p.robot_length / 2.0, p.robot_width / 2.0
        box = [(-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw)]  # length along the heading (+x of the body)
        self.ball = ball = pymunk.Body(1.0, pymunk.moment_for_circle(1.0, 0, p.ball_radius))
        ball.position = (0.0, -0.5)
        ball_shape = pymunk.Circle(ball, p.ball_radius)
        ball_shape.elasticity = p.ball_elasticity
        ball_shape.friction = 0.0
        self.robot_body = robot_body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        robot_body.position = (0.0, 0.0)
        robot_shape = pymunk.Poly(robot_body, box)
        robot_shape.elasticity = 1.0
        robot_shape.friction = 0.0
        space.add(ball, ball_shape, robot_body, robot_shape)
        self.steps = 0
        # the contact test of drive(): within this of touching, the ball and the robot may be in contact
        self._reach2 = (p.ball_radius + CONTACT_MARGIN) ** 2
        self._hl, self._hw = hl, hw
        self._half, self._goal_half = p.half, p.goal_width / 2.0  # the lines of outcome_of
        self._persistence = space.collision_persistence
        self._apart = self._persistence + 1  # steps since the last one that may have had a contact
        self._anchor = self._log = None      # see the module docstring; None: nothing is cached
        # what pymunk holds (see drive()): the robot's velocity and turn rate, a ball at rest
        self._robot_vx = self._robot_vy = self._robot_w = 0.0
        self._ball_still = True
        self.moved = True  # whether the last step (or place) may have changed a pose
        self.place((0.0, 0.0), math.pi / 2, (0.0, 0.5))

    # ------------------------------------------------------------- copying
    def _plain(self) -> tuple:
        return (self.robot_x, self.robot_y, self.robot_theta, self.ball_x, self.ball_y, self.ball_vx, self.ball_vy,
                self.steps)

    def __getstate__(self) -> dict:
        return {"p": self.p, "robot": self.robot, "rng": self.rng, "now": self._plain(),
                "anchor": self._anchor, "log": None if self._log is None else list(self._log)}

    def __setstate__(self, state: dict) -> None:
        Field.__init__(self, state["p"], state["robot"], state["rng"])
        now, anchor, log = state["now"], state["anchor"], state["log"]
        self._restore(now if log is None else anchor)
        for entry in log or ():
            if len(entry) == 3:
                self.drive(*entry)
            else:
                self._restore(entry)
        if self._plain() != now:
            raise RuntimeError("a copied field did not arrive at the state it was copied in")

    def _restore(self, plain: tuple) -> None:
        rx, ry, th, bx, by, bvx, bvy, steps = plain
        self.place((rx, ry), th, (bx, by), (bvx, bvy))
        self.steps = steps

    def place(self, robot_xy, robot_theta: float, ball_xy, ball_v=(0.0, 0.0)) -> None:
        """Put robot and ball at a pose (the ball's speed is given to pymunk at the next step)."""
        rx, ry, th = float(robot_xy[0]), float(robot_xy[1]), float(robot_theta)
        bx, by = float(ball_xy[0]), float(ball_xy[1])
        # World adds its tile offset, (0, 0) for its field 0: 0.0 + x turns -0.0 into 0.0
        self.robot_body.position = (0.0 + rx, 0.0 + ry)
        self.robot_body.angle = th
        self.ball.position = (0.0 + bx, 0.0 + by)
        self.space.reindex_shapes_for_body(self.robot_body)
        self.robot_x, self.robot_y, self.robot_theta = rx, ry, th
        self.cos, self.sin = math.cos(th), math.sin(th)
        self.ball_x, self.ball_y = bx, by
        self.ball_vx, self.ball_vy = float(ball_v[0]), float(ball_v[1])
        self.moved = True
        if self._log is not None:  # contacts may be cached: a copy must be placed here too
            self._log.append(self._plain())

    def wheel_velocities(self, left, right):
        """Eqn 9 (``core.sim.world.wheel_velocities``): arrays of (v, omega) for arrays of commands."""
        return wheel_velocities(left, right, self.p, self.robot)

    def step(self, left: int, right: int) -> int:
        """One primitive (33 ms) with wheel commands left/right in {-1, 0, 1}; the outcome code."""
        v, w = self.wheel_velocities([left], [right])
        return self.drive(float(v[0]), float(w[0]))

    def drive(self, v: float, w: float, turn: float | None = None) -> int:
        """One primitive with the robot's forward speed v and turn rate w (Eqn 9); returns
        the outcome code (``core.sim.world.NONE``, ``GOAL``, ``OUT``). ``turn``: the
        eccentric ball's turn this step (a copy replaying its log), None to draw it.

        pymunk is told only what changed (a kinematic robot keeps its velocity, a ball at
        rest that nothing touched stays at rest where it was), which leaves it in the state
        ``World.drive`` puts it in: only the calls that would not change it are saved."""
        p, robot, ball = self.p, self.robot_body, self.ball
        before = None
        if self._log is None:  # _plain(), written out: a call costs a few per cent of a primitive here
            before = (self.robot_x, self.robot_y, self.robot_theta, self.ball_x, self.ball_y, self.ball_vx,
                      self.ball_vy, self.steps)
        vx, vy = v * self.cos, v * self.sin
        if vx != self._robot_vx or vy != self._robot_vy:
            robot.velocity = self._robot_vx, self._robot_vy = vx, vy
        if w != self._robot_w:
            robot.angular_velocity = self._robot_w = w
        still = self._ball_still and not (self.ball_vx or self.ball_vy)
        if not still:
            ball.velocity = (self.ball_vx, self.ball_vy)
            ball.angular_velocity = 0.0
        self.space.step(p.time_step)
        self.steps += 1
        moved = bool(v or w)
        if moved:
            self.robot_x, self.robot_y = robot.position
            self.robot_theta = th = robot.angle
            self.cos, self.sin = math.cos(th), math.sin(th)
        if not still:
            self.ball_x, self.ball_y = ball.position
        # pymunk found contacts at these poses: was the ball within reach of the robot's box?
        dx, dy = self.ball_x - self.robot_x, self.ball_y - self.robot_y
        c, s = self.cos, self.sin
        along, across = abs(dx * c + dy * s) - self._hl, abs(dy * c - dx * s) - self._hw
        along = along if along > 0.0 else 0.0
        across = across if across > 0.0 else 0.0
        near = along * along + across * across < self._reach2
        if still and not near:
            vx = vy = 0.0
        else:
            moved = True
            self.ball_x, self.ball_y = ball.position
            vx, vy = ball.velocity
            self._ball_still = not (near or vx or vy)
        self.moved = moved
        vx *= p.ball_friction  # paper 6.1: x0.8 per step
        vy *= p.ball_friction
        if vx * vx + vy * vy < p.ball_stop_speed ** 2:  # no decay into subnormal floats
            vx = vy = 0.0
        if self.robot.eccentric_turn:  # the off-centre ball turns a random angle as it rolls
            if turn is None:
                turn = float(self.rng.normal(0.0, self.robot.eccentric_turn))
            c, s = math.cos(turn), math.sin(turn)
            vx, vy = c * vx - s * vy, s * vx + c * vy
        self.ball_vx, self.ball_vy = vx, vy
        if near:
            self._apart = 0
            if before is not None:
                self._anchor, self._log = before, []
        else:
            self._apart += 1
        if self._log is not None:
            self._log.append((v, w, turn))
            if self._apart > self._persistence:  # every cached contact has expired
                self._anchor = self._log = None
        return outcome_of(self.robot_x, self.robot_y, self.ball_x, self.ball_y, self._half, self._goal_half)  # outcome()

    def outcome(self) -> int:
        return outcome_of(self.robot_x, self.robot_y, self.ball_x, self.ball_y, self._half, self._goal_half)

    def poses(self) -> dict[str, tuple]:
        return {"robot_xy": (self.robot_x, self.robot_y), "robot_theta": self.robot_theta,
                "ball_xy": (self.ball_x, self.ball_y), "ball_v": (self.ball_vx, self.ball_vy)}
