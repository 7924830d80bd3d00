"""The geometric mapper of ``core.perception.mapper`` for one pose, in scalar Python.

``mapper._project``, ``_classify_projection``, ``project_features`` and ``classify`` are
written for arrays of N fields; on one field each of their numpy calls costs more than
the arithmetic. ``Projector`` is the same pinhole projection with the math module, the
same operations in the same order on the same parameters (``FieldParams``,
``CameraParams``, ``StateParams``), so it gives the same floats; ``classify_projection``
and ``classify`` are the same class rule (the thresholds of ``StateParams``, the
lost-into-left/right states of ``core.spaces.states``) with the same last-seen-side
memory. tests/test_scalar_mapper.py holds every one equal to its numpy twin over
thousands of random poses and on every class boundary.

A projection is the tuple ``Raw``: (ball_seen, ball_u, ball_rad, goal_seen, u1, u2, h1, h2,
hmax, lat_ball, lat_left, lat_right), the fields of ``mapper._Projection`` for one pose.
Features are the list ``[ball_seen, ball_x, ball_d, goal_seen, goal_x, goal_h, goal_o]``
(``FEATURES``, the keys of ``project_features``). A memory is a list ``[ball, goal]`` of
-1 (left) or +1 (right).
"""
from __future__ import annotations

import math

from core.params import CameraParams, FieldParams, StateParams
from core.spaces import states as S

FEATURES = ("ball_seen", "ball_x", "ball_d", "goal_seen", "goal_x", "goal_h", "goal_o")
_INF = math.inf


class Projector:
    """Exact pinhole projection and classification of one pose (see the module docstring)."""

    def __init__(self, field: FieldParams | None = None, camera: CameraParams | None = None,
                 states: StateParams | None = None):
        self.fp = fp = field or FieldParams()
        self.cam = cam = camera or CameraParams()
        self.sp = sp = states or StateParams()
        # the constants of mapper._project, formed as it forms them
        self.f = f = cam.focal_px
        self.half_w, self.half_h = cam.width / 2.0, cam.height_px / 2.0
        self.k = cam.tan_half_fov
        self.offset = cam.forward_offset
        self.near = cam.near
        self.g = fp.goal_width / 2.0
        self.top_line = fp.half
        self.ball_min_depth = cam.near + fp.ball_radius
        self.f_r = f * fp.ball_radius
        self.f_drop = f * (cam.height - fp.ball_radius)
        top = fp.goal_height - cam.height
        self.f_top, self.f_cam = f * top, f * cam.height
        self.heights_positive = top > 0 and cam.height > 0 and f > 0
        self.min_px = sp.min_visible_px
        # the limits of mapper._classify_projection and mapper.classify
        self.split, self.o_split = sp.position_split, sp.orientation_split
        self.ball_near_r, self.ball_far_r = sp.ball_near_px / 2.0, sp.ball_far_px / 2.0

    # ------------------------------------------------------------ projection
    def project(self, x: float, y: float, c: float, s: float, bx: float, by: float) -> tuple:
        """``mapper._project`` of one pose: robot centre (x, y), heading (cos, sin) = (c, s),
        ball (bx, by). Values of objects not seen are 0.0 (the numpy one leaves anything)."""
        if self.offset:
            cx, cy = x + self.offset * c, y + self.offset * s
        else:
            cx, cy = x, y
        g = self.g
        dx0, dx1, dx2 = bx - cx, -g - cx, g - cx
        dy0, dy1 = by - cy, self.top_line - cy
        lat0, lat1, lat2 = dx0 * s - dy0 * c, dx1 * s - dy1 * c, dx2 * s - dy1 * c
        bz, zl, zr = dx0 * c + dy0 * s, dx1 * c + dy1 * s, dx2 * c + dy1 * s

        ball_seen, u, rad = False, 0.0, 0.0
        if bz > self.ball_min_depth:
            inv_z = 1.0 / bz
            u = self.f * lat0 * inv_z
            rad = self.f_r * inv_z
            v = self.f_drop * inv_z
            half_w = self.half_w
            vis_w = min(u + rad, half_w) - max(u - rad, -half_w)
            ball_seen = vis_w >= self.min_px and v - rad < self.half_h

        # the goal's floor segment clipped to the view wedge (Liang-Barsky, as mapper._project)
        near, k = self.near, self.k
        kzl, kzr = k * zl, k * zr
        t_lo, t_hi = 0.0, 1.0
        for g0, g1 in ((near - zl, near - zr), (lat1 - kzl, lat2 - kzr), (-lat1 - kzl, -lat2 - kzr)):
            d = g1 - g0
            if d < 0:
                t = -g0 / d
                if t > t_lo:
                    t_lo = t
            elif d > 0:
                t = -g0 / d
                if t < t_hi:
                    t_hi = t
            elif g0 > 0:  # parallel to a half-plane it lies outside of: -g0 / 0 = -inf
                t_hi = -_INF
        u1 = u2 = h1 = h2 = hmax = 0.0
        goal_seen = t_hi > t_lo
        if goal_seen:
            f, half_h = self.f, self.half_h
            dlat, dz = lat2 - lat1, zr - zl
            z1 = zl + t_lo * dz
            z2 = zl + t_hi * dz
            z1 = max(z1, near)
            z2 = max(z2, near)
            u1 = f * (lat1 + t_lo * dlat) / z1
            u2 = f * (lat1 + t_hi * dlat) / z2
            h1 = min(self.f_top / z1, half_h) + min(self.f_cam / z1, half_h)
            h2 = min(self.f_top / z2, half_h) + min(self.f_cam / z2, half_h)
            goal_seen = (u2 - u1) >= self.min_px
            hmax = max(h1, h2)
        return ball_seen, u, rad, goal_seen, u1, u2, h1, h2, hmax, lat0, lat1, lat2

    @staticmethod
    def sides(raw: tuple) -> list:
        """``_Projection.sides``: [ball, goal], the true side (-1 left, +1 right) of each object."""
        return [-1 if raw[9] < 0 else 1, -1 if raw[10] + raw[11] < 0 else 1]

    def features(self, raw: tuple) -> list:
        """``project_features`` of a projection, as the list ``FEATURES``."""
        ball_seen, u, rad, goal_seen, u1, u2, h1, h2, hmax = raw[:9]
        half_w = self.half_w
        return [ball_seen, u / half_w if ball_seen else 0.0, 2.0 * rad if ball_seen else 0.0,
                goal_seen, (u1 + u2) / (2.0 * half_w) if goal_seen else 0.0, hmax if goal_seen else 0.0,
                (h2 - h1) / (hmax if hmax > 0 else 1.0) if goal_seen else 0.0]

    # -------------------------------------------------------- classification
    def _three_way(self, value: float, split: float) -> int:
        """``mapper._three_way(value, -split, split)``."""
        return (value >= -split) + (value > split)

    def classify_projection(self, raw: tuple, memory: list) -> int:
        """``mapper._classify_projection`` of one projection; updates ``memory`` in place."""
        ball_seen, u, rad, goal_seen, u1, u2, h1, h2, hmax = raw[:9]
        sp = self.sp
        if ball_seen:
            pos = u / self.half_w
            memory[0] = 1 if pos >= 0 else -1
            ball = self._three_way(pos, self.split) * 3 + (rad < self.ball_near_r) + (rad < self.ball_far_r)
        else:
            ball = S.BALL_LOST_LEFT if memory[0] < 0 else S.BALL_LOST_RIGHT
        if goal_seen:
            pos = (u1 + u2) / (2.0 * self.half_w)
            memory[1] = 1 if pos >= 0 else -1
            if self.heights_positive:
                orient = (h2 - h1) / hmax
            else:
                orient = (h2 - h1) / (hmax if hmax > 0 else 1.0)
            goal = (self._three_way(pos, self.split) * 9 + ((hmax < sp.goal_near_px) + (hmax < sp.goal_far_px)) * 3
                    + self._three_way(orient, self.o_split))
        else:
            goal = S.GOAL_LOST_LEFT if memory[1] < 0 else S.GOAL_LOST_RIGHT
        return ball * S.N_GOAL + goal

    def classify(self, feat: list, memory: list) -> int:
        """``mapper.classify`` of one pose's features (the list ``FEATURES``); updates ``memory``."""
        ball_seen, bx, bd, goal_seen, gx, gh, go = feat
        sp = self.sp
        if ball_seen:
            memory[0] = -1 if bx < 0 else 1
            ball = self._three_way(bx, self.split) * 3 + (bd < sp.ball_near_px) + (bd < sp.ball_far_px)
        else:
            ball = S.BALL_LOST_LEFT if memory[0] < 0 else S.BALL_LOST_RIGHT
        if goal_seen:
            memory[1] = -1 if gx < 0 else 1
            goal = (self._three_way(gx, self.split) * 9 + ((gh < sp.goal_near_px) + (gh < sp.goal_far_px)) * 3
                    + self._three_way(go, self.o_split))
        else:
            goal = S.GOAL_LOST_LEFT if memory[1] < 0 else S.GOAL_LOST_RIGHT
        return ball * S.N_GOAL + goal


class FieldMapper(Projector):
    """A mapper of one field in scalar Python, what ``make_mapper`` builds for N fields
    (core.perception.factory.make_field_mapper makes one): the geometric projection, or
    ``measure(robot_xy, robot_theta, ball_xy)`` giving the features (the vision mapper's
    ``measure_one``); the noise and delay of a ``NoiseModel`` (its field 0) when given.

    It maps a pose object with float attributes ``robot_x``, ``robot_y``, ``robot_theta``,
    ``cos``, ``sin``, ``ball_x``, ``ball_y`` (a ``core.sim.field.Field``). ``memory`` is the
    last-seen-side memory [ball, goal]."""

    def __init__(self, field: FieldParams | None = None, camera: CameraParams | None = None,
                 states: StateParams | None = None, noise=None, measure=None, name: str = "geometric"):
        super().__init__(field, camera, states)
        self.noise = noise
        self.measure = measure
        self.name = name
        self.memory = [1, 1]

    def _project_pose(self, f) -> tuple:
        return self.project(f.robot_x, f.robot_y, f.cos, f.sin, f.ball_x, f.ball_y)

    def reset_and_map(self, f) -> int:
        """A new attempt at pose f: the memory seeded from where the objects really are (as
        ``GeometricMapper.reset``), the delay line emptied; returns the state of f."""
        raw = self._project_pose(f)
        self.memory = self.sides(raw)
        if self.noise is None and self.measure is None:  # GeometricMapper.reset_and_map
            return self.classify_projection(raw, self.memory)
        if self.noise is not None:
            self.noise.reset(0)
        return self.map(f)

    def map(self, f) -> int:
        """The state of pose f; updates the memory (and the noise model's state)."""
        if self.measure is None:
            raw = self._project_pose(f)
            if self.noise is None:
                return self.classify_projection(raw, self.memory)
            feat = self.features(raw)
        else:
            feat = self.measure((f.robot_x, f.robot_y), f.robot_theta, (f.ball_x, f.ball_y))
        if self.noise is None:
            return self.classify(feat, self.memory)
        return self.noise.state_one(feat, self.memory, self)
