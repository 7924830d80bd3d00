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

from core.params import FieldParams
from core.sim.robot import RobotModel

NONE, GOAL, OUT = 0, 1, 2
OUTCOME_NAMES = {NONE: None, GOAL: "goal", OUT: "out"}

_SET_FLAGS = pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY
_GET_FLAGS = pb.BodyFields.POSITION | pb.BodyFields.ANGLE | pb.BodyFields.VELOCITY


def wheel_velocities(left, right, p: FieldParams, robot: RobotModel):
    """Eqn 9: (v, omega) from wheel commands in {-1, 0, 1}; equal wheel radii unless the
    robot model gives them a mismatch m (R_r = R (1 + m/2), R_l = R (1 - m/2))."""
    u = p.wheel_speed
    vl = np.asarray(left, dtype=float) * u
    vr = np.asarray(right, dtype=float) * u
    m = robot.wheel_mismatch
    if m:
        vl, vr = vl * (1.0 - m / 2.0), vr * (1.0 + m / 2.0)
    return 0.5 * (vr + vl), (vr - vl) / p.wheel_base


def ball_after_step(vx, vy, p: FieldParams, turn=None):
    """Paper 6.1: the ball's velocity after a step, times ``ball_friction`` ('viscous
    friction') and stopped below ``ball_stop_speed`` (a speed times 0.8 each step would decay
    into subnormal floats, which slow arithmetic); an eccentric ball (core.sim.robot) then
    turns by ``turn`` rad. Arrays of fields; the scalar Field writes the same rule for one."""
    vx = vx * p.ball_friction
    vy = vy * p.ball_friction
    speed2 = vx * vx
    speed2 += vy * vy
    stop = speed2 < p.ball_stop_speed ** 2
    vx, vy = np.where(stop, 0.0, vx), np.where(stop, 0.0, vy)
    if turn is not None:
        c, s = np.cos(turn), np.sin(turn)
        vx, vy = c * vx - s * vy, s * vx + c * vy
    return vx, vy


def outcome_codes(rows: np.ndarray, p: FieldParams) -> np.ndarray:
    """Outcome code per field from rows (4, n) = robot x, robot y, ball x, ball y: out when the
    robot centre or the ball is beyond a line, a goal when the ball crosses the goal line
    between the posts (a goal is out too: GOAL = 2 OUT - 1), NONE elsewhere."""
    h = p.half
    dist = np.abs(rows)
    out = np.logical_or.reduce(dist > h, axis=0)
    goal = rows[3] > h
    goal &= dist[2] <= p.goal_width / 2.0
    code = out.view(np.int8) * np.int8(OUT)
    code -= goal.view(np.int8)
    return code


def outcome_of(robot_x: float, robot_y: float, ball_x: float, ball_y: float, half: float, goal_half: float) -> int:
    """``World.outcomes`` of one field in scalar Python (core.sim.field), with ``half`` =
    ``FieldParams.half`` and ``goal_half`` = ``FieldParams.goal_width / 2``: GOAL where the
    ball crossed the goal line between the posts, else OUT where the robot centre or the
    ball is beyond a line, else NONE (tests/test_field.py holds the two equal, on the lines
    too)."""
    if abs(robot_x) > half or abs(robot_y) > half or abs(ball_x) > half or abs(ball_y) > half:
        return GOAL if ball_y > half and abs(ball_x) <= goal_half else OUT
    return NONE


class World:
    """N soccer fields stepped together. All arrays are in field-local coordinates."""

    def __init__(self, n_fields: int = 1, params: FieldParams | None = None, robot: RobotModel | None = None,
                 rng: np.random.Generator | None = None):
        """``robot``: the real robot's physical effects (core.sim.robot; None: ideal), whose
        random ball turns draw from ``rng``."""
        if n_fields < 1:
            raise ValueError("n_fields must be at least 1")
        self.p = params or FieldParams()
        self.robot = robot or RobotModel()
        if self.robot.eccentric_turn and rng is None:
            raise ValueError("an eccentric ball needs a random generator (rng)")
        self.rng = rng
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

        # pymunk iterates bodies in its own order (insertion order: ball, robot, ball, ...):
        # find each body's record row once; evenly spaced rows make strided views of the records
        buf = pb.Buffer()
        pb.get_space_bodies(self.space, pb.BodyFields.BODY_ID, buf)
        ids = np.frombuffer(buf.int_buf(), dtype=np.uintp).astype(np.int64)
        row_of = {int(b): r for r, b in enumerate(ids)}
        self._ball_row = self._as_slice(np.array([row_of[b.id] for b in self.ball_bodies]))
        self._robot_row = self._as_slice(np.array([row_of[b.id] for b in self.robot_bodies]))
        if not (isinstance(self._ball_row, slice) and isinstance(self._robot_row, slice)):
            raise RuntimeError("pymunk did not keep the bodies in insertion order")
        self._n_bodies = len(ids)
        self._set_records = np.zeros((self._n_bodies, 3))  # vx, vy, w in layout order
        lay = pb.get_body_layout(_SET_FLAGS)
        sv, sw = lay[pb.BodyFields.VELOCITY][0], lay[pb.BodyFields.ANGULAR_VELOCITY][0]
        rec, rr, br = self._set_records, self._robot_row, self._ball_row
        # views into the records: what step() writes (the balls' angular velocity stays 0)
        self._set_robot_vx, self._set_robot_vy, self._set_robot_w = rec[rr, sv], rec[rr, sv + 1], rec[rr, sw]
        self._set_ball_v = rec[br, sv:sv + 2].T  # (2, n): rows vx, vy
        self._set_buf = pb.Buffer()
        self._set_buf.set_float_buf(rec.reshape(-1))
        lay = pb.get_body_layout(_GET_FLAGS)
        self._get_stride = lay.float_stride
        self._get_pos = lay[pb.BodyFields.POSITION][0]
        self._get_ang = lay[pb.BodyFields.ANGLE][0]
        self._get_vel = lay[pb.BodyFields.VELOCITY][0]
        self._get_buf = pb.Buffer()

        # Poses are stored by coordinate: robot_xy, ball_xy and ball_v are (n, 2) views of
        # (2, n) rows, so the batch arithmetic runs along contiguous rows of n fields.
        self._offset_rows = np.ascontiguousarray(self.offset.T)
        self._set_poses(np.zeros((4, self.n)))
        self.robot_theta = np.full(self.n, math.pi / 2)
        self.ball_v = np.zeros((2, self.n)).T
        self._heading = None  # (cos, sin) of robot_theta, shared by step() and the mapper
        self.steps = 0
        self.place_many(np.arange(self.n), np.zeros((self.n, 2)), np.full(self.n, math.pi / 2),
                        np.tile([0.0, 0.5], (self.n, 1)))

    @staticmethod
    def _as_slice(rows: np.ndarray):
        """Evenly spaced rows as a slice (views instead of fancy-index copies), else the array."""
        if len(rows) == 1:
            return slice(int(rows[0]), int(rows[0]) + 1)
        step = int(rows[1] - rows[0]) if len(rows) > 1 else 1
        if step > 0 and np.array_equal(rows, rows[0] + step * np.arange(len(rows))):
            return slice(int(rows[0]), int(rows[0]) + step * len(rows), step)
        return rows

    def _set_poses(self, rows: np.ndarray) -> None:
        """rows (4, n): robot x, robot y, ball x, ball y."""
        self._rows = rows
        self.robot_xy, self.ball_xy = rows[0:2].T, rows[2:4].T

    # ----------------------------------------------------------------- placing
    def place(self, i: int, robot_xy, robot_theta: float, ball_xy, ball_v=(0.0, 0.0)) -> None:
        """Put robot and ball of field i at a pose (field-local coordinates)."""
        self.place_many([i], [robot_xy], [robot_theta], [ball_xy], [ball_v])

    def place_many(self, idx, robot_xy, robot_theta, ball_xy, ball_v=None) -> None:
        """``place`` for fields idx (distinct) at once; ball_v None: balls at rest."""
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        robot_xy = np.asarray(robot_xy, dtype=float).reshape(-1, 2)
        robot_theta = np.asarray(robot_theta, dtype=float).reshape(-1)
        ball_xy = np.asarray(ball_xy, dtype=float).reshape(-1, 2)
        offset = self.offset[idx]
        robot_at, ball_at = (offset + robot_xy).tolist(), (offset + ball_xy).tolist()
        # Velocities are not given to pymunk here: step() sets every body's velocity
        # before it steps the space (ball_v from self.ball_v).
        for i, r_at, th, b_at in zip(idx.tolist(), robot_at, robot_theta.tolist(), ball_at):
            robot = self.robot_bodies[i]
            robot.position = r_at
            robot.angle = th
            self.ball_bodies[i].position = b_at
            self.space.reindex_shapes_for_body(robot)
        self.robot_xy[idx] = robot_xy
        self.robot_theta[idx] = robot_theta
        if self._heading is not None:
            self._heading[0][idx], self._heading[1][idx] = np.cos(robot_theta), np.sin(robot_theta)
        self.ball_xy[idx] = ball_xy
        self.ball_v[idx] = 0.0 if ball_v is None else np.asarray(ball_v, dtype=float).reshape(-1, 2)

    def poses(self) -> dict[str, np.ndarray]:
        return {
            "robot_xy": self.robot_xy.copy(),
            "robot_theta": self.robot_theta.copy(),
            "ball_xy": self.ball_xy.copy(),
            "ball_v": self.ball_v.copy(),
        }

    def heading(self) -> tuple[np.ndarray, np.ndarray]:
        """(cos, sin) of every robot heading, computed once per step (read-only; kept
        up to date by step() and place(), so change poses only through those)."""
        if self._heading is None:
            self._heading = (np.cos(self.robot_theta), np.sin(self.robot_theta))
        return self._heading

    # ---------------------------------------------------------------- stepping
    def wheel_velocities(self, left, right):
        """Eqn 9 (``wheel_velocities``) for this world's field and robot."""
        return wheel_velocities(left, right, self.p, self.robot)

    def step(self, left, right, active=None) -> np.ndarray:
        """Advance every field by one primitive (33 ms). left/right: wheel commands
        (-1 back, 0 stop, +1 forward) per field. Fields not ``active`` stand still.
        Returns the outcome code of each field."""
        v, w = self.wheel_velocities(left, right)
        return self.drive(v, w, active)

    def drive(self, v, w, active=None) -> np.ndarray:
        """``step`` with the robots' forward speed v and turn rate w (Eqn 9) given."""
        p = self.p
        if active is not None:
            v = np.where(active, v, 0.0)
            w = np.where(active, w, 0.0)
        cos, sin = self.heading()
        np.multiply(v, cos, out=self._set_robot_vx)
        np.multiply(v, sin, out=self._set_robot_vy)
        self._set_robot_w[...] = w
        self._set_ball_v[...] = (self.ball_v if active is None else np.where(active[:, None], self.ball_v, 0.0)).T
        pb.set_space_bodies(self.space, _SET_FLAGS, self._set_buf)
        self.space.step(p.time_step)

        self._get_buf.clear()
        pb.get_space_bodies(self.space, _GET_FLAGS, self._get_buf)
        data = np.frombuffer(self._get_buf.float_buf(), dtype=np.float64).reshape(-1, self._get_stride)
        rr, br, pos, vel = self._robot_row, self._ball_row, self._get_pos, self._get_vel
        rows = np.empty((4, self.n))
        off_x, off_y = self._offset_rows
        np.subtract(data[rr, pos], off_x, out=rows[0])
        np.subtract(data[rr, pos + 1], off_y, out=rows[1])
        np.subtract(data[br, pos], off_x, out=rows[2])
        np.subtract(data[br, pos + 1], off_y, out=rows[3])
        self._set_poses(rows)
        self.robot_theta = data[rr, self._get_ang].copy()
        self._heading = None
        turn = self.rng.normal(0.0, self.robot.eccentric_turn, self.n) if self.robot.eccentric_turn else None
        self.ball_v = np.stack(ball_after_step(data[br, vel], data[br, vel + 1], p, turn)).T
        self.steps += 1
        return self.outcomes()

    def outcomes(self) -> np.ndarray:
        return outcome_codes(self._rows, self.p)
