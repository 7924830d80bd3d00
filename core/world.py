"""The field of paper Section 6.1 in pymunk: N fields tiled far apart in one Space.

Each field holds a robot (a kinematic box that does not yield: the ball's mass is
negligible against it, paper 6.1) and a ball (a dynamic circle that bounces off it
elastically and loses 20% of its speed every step). Field coordinates are local to
a field: origin at the field centre, x to the right, y towards the goal, which
spans |x| <= goal_width/2 on the top line y = +field_size/2. Robot heading theta is
measured from +x, counter-clockwise.

The whole batch advances in one ``space.step`` with bulk velocity/pose I/O through
``pymunk.batch``; N = 1 goes through the same code.

Outcomes (per field, per step): ``NONE`` (0), ``GOAL`` (1): the ball centre crossed the
goal line between the posts; ``OUT`` (2): the robot centre left the field or the ball
left it anywhere else.
"""
from __future__ import annotations

import math

import numpy as np
import pymunk
import pymunk.batch as pb

from .params import FieldParams

NONE, GOAL, OUT = 0, 1, 2
OUTCOME_NAMES = {NONE: None, GOAL: "goal", OUT: "out"}

_SET_FLAGS = pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY
_GET_FLAGS = pb.BodyFields.POSITION | pb.BodyFields.ANGLE | pb.BodyFields.VELOCITY


class World:
    """N soccer fields stepped together. All arrays are in field-local coordinates."""

    def __init__(self, n_fields: int = 1, params: FieldParams | None = None):
        if n_fields < 1:
            raise ValueError("n_fields must be at least 1")
        self.p = params or FieldParams()
        self.n = int(n_fields)
        p = self.p
        self.space = pymunk.Space()
        self.space.collision_slop = p.collision_slop
        self.space.iterations = 10
        cols = int(math.ceil(math.sqrt(self.n)))
        idx = np.arange(self.n)
        self.offset = np.stack([(idx % cols) * p.tile_spacing, (idx // cols) * p.tile_spacing], axis=1).astype(float)

        self.robot_bodies: list[pymunk.Body] = []
        self.ball_bodies: list[pymunk.Body] = []
        hl, hw = p.robot_length / 2.0, p.robot_width / 2.0
        box = [(-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw)]  # length along the heading (+x of the body)
        for i in range(self.n):
            ball = pymunk.Body(1.0, pymunk.moment_for_circle(1.0, 0, p.ball_radius))
            ball.position = tuple(self.offset[i] + (0.0, -0.5))
            ball_shape = pymunk.Circle(ball, p.ball_radius)
            ball_shape.elasticity = p.ball_elasticity
            ball_shape.friction = 0.0
            robot = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            robot.position = tuple(self.offset[i])
            robot_shape = pymunk.Poly(robot, box)
            robot_shape.elasticity = 1.0
            robot_shape.friction = 0.0
            self.space.add(ball, ball_shape, robot, robot_shape)
            self.ball_bodies.append(ball)
            self.robot_bodies.append(robot)

        # pymunk iterates bodies in its own order: find each body's record row once.
        buf = pb.Buffer()
        pb.get_space_bodies(self.space, pb.BodyFields.BODY_ID, buf)
        ids = np.frombuffer(buf.int_buf(), dtype=np.uintp).astype(np.int64)
        row_of = {int(b): r for r, b in enumerate(ids)}
        self._ball_row = self._as_slice(np.array([row_of[b.id] for b in self.ball_bodies]))
        self._robot_row = self._as_slice(np.array([row_of[b.id] for b in self.robot_bodies]))
        self._n_bodies = len(ids)
        self._set_records = np.zeros((self._n_bodies, 3))  # vx, vy, w in layout order
        lay = pb.get_body_layout(_SET_FLAGS)
        self._set_v = lay[pb.BodyFields.VELOCITY][0]
        self._set_w = lay[pb.BodyFields.ANGULAR_VELOCITY][0]
        self._set_buf = pb.Buffer()
        self._set_buf.set_float_buf(self._set_records.reshape(-1))
        lay = pb.get_body_layout(_GET_FLAGS)
        self._get_stride = lay.float_stride
        self._get_pos = lay[pb.BodyFields.POSITION][0]
        self._get_ang = lay[pb.BodyFields.ANGLE][0]
        self._get_vel = lay[pb.BodyFields.VELOCITY][0]
        self._get_buf = pb.Buffer()

        self.robot_xy = np.zeros((self.n, 2))
        self.robot_theta = np.full(self.n, math.pi / 2)
        self.ball_xy = np.zeros((self.n, 2))
        self.ball_v = np.zeros((self.n, 2))
        self._heading = None  # (cos, sin) of robot_theta, shared by step() and the mapper
        self.steps = 0
        for i in range(self.n):
            self.place(i, (0.0, 0.0), math.pi / 2, (0.0, 0.5))

    @staticmethod
    def _as_slice(rows: np.ndarray):
        """Evenly spaced rows as a slice (views instead of fancy-index copies), else the array."""
        if len(rows) == 1:
            return slice(int(rows[0]), int(rows[0]) + 1)
        step = int(rows[1] - rows[0]) if len(rows) > 1 else 1
        if step > 0 and np.array_equal(rows, rows[0] + step * np.arange(len(rows))):
            return slice(int(rows[0]), int(rows[0]) + step * len(rows), step)
        return rows

    # ----------------------------------------------------------------- placing
    def place(self, i: int, robot_xy, robot_theta: float, ball_xy, ball_v=(0.0, 0.0)) -> None:
        """Put robot and ball of field i at a pose (field-local coordinates)."""
        rx, ry = float(robot_xy[0]), float(robot_xy[1])
        bx, by = float(ball_xy[0]), float(ball_xy[1])
        ox, oy = self.offset[i]
        robot = self.robot_bodies[i]
        robot.position = (ox + rx, oy + ry)
        robot.angle = float(robot_theta)
        robot.velocity = (0.0, 0.0)
        robot.angular_velocity = 0.0
        ball = self.ball_bodies[i]
        ball.position = (ox + bx, oy + by)
        ball.velocity = (float(ball_v[0]), float(ball_v[1]))
        ball.angular_velocity = 0.0
        self.space.reindex_shapes_for_body(robot)
        self.robot_xy[i] = (rx, ry)
        self.robot_theta[i] = float(robot_theta)
        if self._heading is not None:
            self._heading[0][i], self._heading[1][i] = np.cos(self.robot_theta[i]), np.sin(self.robot_theta[i])
        self.ball_xy[i] = (bx, by)
        self.ball_v[i] = (float(ball_v[0]), float(ball_v[1]))

    def poses(self) -> dict[str, np.ndarray]:
        return {
            "robot_xy": self.robot_xy.copy(),
            "robot_theta": self.robot_theta.copy(),
            "ball_xy": self.ball_xy.copy(),
            "ball_v": self.ball_v.copy(),
        }

    def heading(self) -> tuple[np.ndarray, np.ndarray]:
        """(cos, sin) of every robot heading, computed once per step (read-only)."""
        if self._heading is None:
            self._heading = (np.cos(self.robot_theta), np.sin(self.robot_theta))
        return self._heading

    # ---------------------------------------------------------------- stepping
    def wheel_velocities(self, left, right):
        """Eqn 9 with equal wheel radii: (v, omega) from wheel commands in {-1, 0, 1}."""
        u = self.p.wheel_speed
        vl = np.asarray(left, dtype=float) * u
        vr = np.asarray(right, dtype=float) * u
        return 0.5 * (vr + vl), (vr - vl) / self.p.wheel_base

    def step(self, left, right, active=None) -> np.ndarray:
        """Advance every field by one primitive (33 ms). left/right: wheel commands
        (-1 back, 0 stop, +1 forward) per field. Fields not ``active`` stand still.
        Returns the outcome code of each field."""
        p = self.p
        v, w = self.wheel_velocities(left, right)
        if active is not None:
            v = np.where(active, v, 0.0)
            w = np.where(active, w, 0.0)
        rec = self._set_records
        rr = self._robot_row
        cos, sin = self.heading()
        rec[rr, self._set_v] = v * cos
        rec[rr, self._set_v + 1] = v * sin
        rec[rr, self._set_w] = w
        br = self._ball_row
        bv = self.ball_v if active is None else np.where(active[:, None], self.ball_v, 0.0)
        rec[br, self._set_v] = bv[:, 0]
        rec[br, self._set_v + 1] = bv[:, 1]
        rec[br, self._set_w] = 0.0
        pb.set_space_bodies(self.space, _SET_FLAGS, self._set_buf)
        self.space.step(p.time_step)

        self._get_buf.clear()
        pb.get_space_bodies(self.space, _GET_FLAGS, self._get_buf)
        data = np.frombuffer(self._get_buf.float_buf(), dtype=np.float64).reshape(-1, self._get_stride)
        pos = self._get_pos
        self.robot_xy = data[rr, pos:pos + 2] - self.offset
        self.robot_theta = np.array(data[rr, self._get_ang])
        self._heading = None
        self.ball_xy = data[br, pos:pos + 2] - self.offset
        ball_v = data[br, self._get_vel:self._get_vel + 2] * p.ball_friction  # paper 6.1: x0.8 per step (a copy)
        slow = np.einsum("ij,ij->i", ball_v, ball_v) < p.ball_stop_speed ** 2
        ball_v[slow] = 0.0  # no subnormal decay (STYLE.md)
        self.ball_v = ball_v
        self.steps += 1
        return self.outcomes()

    def outcomes(self) -> np.ndarray:
        p = self.p
        h = p.half
        bx, by = self.ball_xy[:, 0], self.ball_xy[:, 1]
        goal = (by > h) & (np.abs(bx) <= p.goal_width / 2.0)
        ball_out = (np.abs(bx) > h) | (np.abs(by) > h)
        robot_out = (np.abs(self.robot_xy[:, 0]) > h) | (np.abs(self.robot_xy[:, 1]) > h)
        out = np.where(goal, NONE, np.where(ball_out | robot_out, OUT, NONE))
        return np.where(goal, GOAL, out).astype(np.int8)
