"""State mappers: from what the camera sees to one of the 319 states (paper 4.1a).

A mapper turns the robot's view into *features*, the image quantities the paper's
state discrimination uses (Section 6.2: positions and sizes of ball and goal, and the
goal's orientation), and ``classify`` turns features into sub-states with the class
thresholds of ``StateParams``. Both mappers share ``classify`` and the memory of the
side an object was last seen on (the lost-into-left/right states, paper 4.1a and 7b-4),
so they differ only in how the features are measured:

* ``GeometricMapper`` projects the true ball and goal through the pinhole camera;
* the vision mapper (core/vision.py) measures them in a rendered OpenCV image.

Features, per field (image x is normalised to [-1, 1], left negative):

``ball_seen``, ``ball_x`` (centre), ``ball_d`` (diameter, px);
``goal_seen``, ``goal_x`` (centre of the visible part), ``goal_h`` (image height of
the goal's taller visible side, px, clipped by the frame), ``goal_o`` (relative height
difference of its right and left visible sides: the nearer side looks taller).
"""
from __future__ import annotations

import numpy as np

from . import states as S
from .params import CameraParams, FieldParams, StateParams


def camera_frame(robot_xy, robot_theta, cam: CameraParams):
    """Camera centre and its forward/right unit vectors on the floor plane."""
    theta = np.asarray(robot_theta, dtype=float)
    fwd = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    right = np.stack([np.sin(theta), -np.cos(theta)], axis=-1)
    centre = np.asarray(robot_xy, dtype=float) + cam.forward_offset * fwd
    return centre, fwd, right


def to_camera(points, centre, fwd, right):
    """Floor points (N, 2) -> camera lateral x (right positive) and depth z."""
    rel = np.asarray(points, dtype=float) - centre
    return np.einsum("ij,ij->i", rel, right), np.einsum("ij,ij->i", rel, fwd)


def project_features(robot_xy, robot_theta, ball_xy, fp: FieldParams, cam: CameraParams,
                     sp: StateParams) -> dict[str, np.ndarray]:
    """Exact pinhole features of ball and goal for poses (vectorised over N fields)."""
    robot_xy = np.asarray(robot_xy, dtype=float).reshape(-1, 2)
    ball_xy = np.asarray(ball_xy, dtype=float).reshape(-1, 2)
    theta = np.asarray(robot_theta, dtype=float).reshape(-1)
    f = cam.focal_px
    half_w, half_h = cam.width / 2.0, cam.height_px / 2.0
    k = cam.tan_half_fov
    c, s = np.cos(theta), np.sin(theta)
    cx = robot_xy[:, 0] + cam.forward_offset * c
    cy = robot_xy[:, 1] + cam.forward_offset * s

    # ball: a sphere of radius r resting on the floor; its image is (nearly) a disc.
    # camera lateral x = rel . (sin, -cos), depth z = rel . (cos, sin)
    r = fp.ball_radius
    dx = ball_xy[:, 0] - cx
    dy = ball_xy[:, 1] - cy
    bx = dx * s - dy * c
    bz = dx * c + dy * s
    front = bz > cam.near + r
    inv_z = 1.0 / np.where(front, bz, 1.0)
    u = f * bx * inv_z
    rad = f * r * inv_z
    v = f * (cam.height - r) * inv_z  # below the horizon, px
    vis_w = np.minimum(u + rad, half_w) - np.maximum(u - rad, -half_w)
    ball_seen = front & (vis_w >= sp.min_visible_px) & (v - rad < half_h)

    # goal: a blue panel goal_width x goal_height on the top line; clip the floor
    # segment between its posts to the view wedge z >= near, |x| <= k z
    g = fp.goal_width / 2.0
    dy = fp.half - cy
    dxa = -g - cx
    dxb = g - cx
    ax = dxa * s - dy * c
    az = dxa * c + dy * s
    bxg = dxb * s - dy * c
    bzg = dxb * c + dy * s
    t_lo = np.zeros_like(ax)
    t_hi = np.ones_like(ax)
    for g0, g1 in ((cam.near - az, cam.near - bzg),            # near - z <= 0
                   (ax - k * az, bxg - k * bzg),              # x - k z <= 0
                   (-ax - k * az, -bxg - k * bzg)):           # -x - k z <= 0
        d = g1 - g0  # g0 + t d <= 0
        nz = d != 0
        t_star = -g0 / np.where(nz, d, 1.0)
        np.minimum(t_hi, np.where(d > 0, t_star, 1.0), out=t_hi)
        np.maximum(t_lo, np.where(d < 0, t_star, 0.0), out=t_lo)
        t_hi[~nz & (g0 > 0)] = -1.0
    ok = t_hi > t_lo
    ex, ez = bxg - ax, bzg - az
    x1 = ax + t_lo * ex
    z1 = np.where(ok, np.maximum(az + t_lo * ez, cam.near), 1.0)
    x2 = ax + t_hi * ex
    z2 = np.where(ok, np.maximum(az + t_hi * ez, cam.near), 1.0)
    u1 = f * x1 / z1
    u2 = f * x2 / z2
    top = fp.goal_height - cam.height  # goal top above the camera, m
    h1 = np.minimum(f * top / z1, half_h) + np.minimum(f * cam.height / z1, half_h)
    h2 = np.minimum(f * top / z2, half_h) + np.minimum(f * cam.height / z2, half_h)
    # the segment runs from the left post (t=0) to the right post (t=1) in the world;
    # seen from the field, the world's left post is on the image's left (u1 < u2)
    goal_seen = ok & ((u2 - u1) >= sp.min_visible_px)
    hmax = np.maximum(h1, h2)
    return {
        "ball_seen": ball_seen,
        "ball_x": np.where(ball_seen, u / half_w, 0.0),
        "ball_d": np.where(ball_seen, 2.0 * rad, 0.0),
        "goal_seen": goal_seen,
        "goal_x": np.where(goal_seen, (u1 + u2) / (2.0 * half_w), 0.0),
        "goal_h": np.where(goal_seen, hmax, 0.0),
        "goal_o": np.where(goal_seen, (h2 - h1) / np.where(hmax > 0, hmax, 1.0), 0.0),
        # the true side of each object, used only to seed the lost-side memory at a reset
        "ball_side": np.where(bx < 0, -1, 1).astype(np.int8),
        "goal_side": np.where(ax + bxg < 0, -1, 1).astype(np.int8),
    }


def _three_way(value, low, high):
    """0 below ``low``, 1 from ``low`` to ``high``, 2 above: (value >= low) + (value > high)."""
    return (value >= low).astype(np.int64) + (value > high)


def classify(feat: dict[str, np.ndarray], ball_memory: np.ndarray, goal_memory: np.ndarray,
             sp: StateParams) -> np.ndarray:
    """Features -> state indices; updates the last-seen-side memories in place
    (-1 left, +1 right), which name the lost-into-left/right states (paper 4.1a).

    Position: Left below -split, Right above +split (codes 0, 1, 2 = L, C, R).
    Size: Near at or above the near limit, Far below the far limit (0, 1, 2 = N, M, F).
    Orientation: Left-oriented below -split, Right-oriented above +split."""
    bseen, gseen = feat["ball_seen"], feat["goal_seen"]
    bx, gx = feat["ball_x"], feat["goal_x"]
    ball_memory[bseen] = np.where(bx[bseen] < 0, -1, 1)
    goal_memory[gseen] = np.where(gx[gseen] < 0, -1, 1)
    split = sp.position_split
    bd = feat["ball_d"]
    bsize = (bd < sp.ball_near_px).astype(np.int64) + (bd < sp.ball_far_px)
    ball = np.where(bseen, _three_way(bx, -split, split) * 3 + bsize,
                    np.where(ball_memory < 0, S.BALL_LOST_LEFT, S.BALL_LOST_RIGHT))
    gh = feat["goal_h"]
    gsize = (gh < sp.goal_near_px).astype(np.int64) + (gh < sp.goal_far_px)
    orient = _three_way(feat["goal_o"], -sp.orientation_split, sp.orientation_split)
    goal = np.where(gseen, _three_way(gx, -split, split) * 9 + gsize * 3 + orient,
                    np.where(goal_memory < 0, S.GOAL_LOST_LEFT, S.GOAL_LOST_RIGHT))
    return (ball * S.N_GOAL + goal).astype(np.int64)


class GeometricMapper:
    """Maps the true poses of N fields to states through the exact pinhole projection.

    Interface shared with the vision mapper: ``reset(world, idx)`` seeds the memory
    of fields ``idx`` from where the objects really are (as if the robot had glimpsed
    around before the attempt), ``map(world)`` returns the state of every field and
    updates the memory; ``last_features`` holds the features of the last call.
    """

    name = "geometric"

    def __init__(self, n_fields: int, field: FieldParams | None = None, camera: CameraParams | None = None,
                 states: StateParams | None = None):
        self.n = n_fields
        self.fp = field or FieldParams()
        self.cam = camera or CameraParams()
        self.sp = states or StateParams()
        self.ball_memory = np.ones(n_fields, dtype=np.int8)
        self.goal_memory = np.ones(n_fields, dtype=np.int8)
        self.last_features: dict[str, np.ndarray] | None = None

    def features(self, robot_xy, robot_theta, ball_xy):
        return project_features(robot_xy, robot_theta, ball_xy, self.fp, self.cam, self.sp)

    def reset(self, world, idx) -> None:
        idx = np.atleast_1d(np.asarray(idx))
        feat = self.features(world.robot_xy[idx], world.robot_theta[idx], world.ball_xy[idx])
        self.ball_memory[idx] = feat["ball_side"]
        self.goal_memory[idx] = feat["goal_side"]

    def map(self, world, idx=None) -> np.ndarray:
        """States of all fields (or of fields idx); updates their lost-side memory."""
        if idx is None:
            feat = self.features(world.robot_xy, world.robot_theta, world.ball_xy)
            self.last_features = feat
            return classify(feat, self.ball_memory, self.goal_memory, self.sp)
        idx = np.atleast_1d(np.asarray(idx))
        feat = self.features(world.robot_xy[idx], world.robot_theta[idx], world.ball_xy[idx])
        bm, gm = self.ball_memory[idx], self.goal_memory[idx]
        out = classify(feat, bm, gm, self.sp)
        self.ball_memory[idx], self.goal_memory[idx] = bm, gm
        return out

    def reset_and_map(self, world, idx) -> np.ndarray:
        """``reset(world, idx)`` then ``map(world, idx)`` with one projection."""
        idx = np.atleast_1d(np.asarray(idx))
        feat = self.features(world.robot_xy[idx], world.robot_theta[idx], world.ball_xy[idx])
        bm, gm = feat["ball_side"].copy(), feat["goal_side"].copy()
        out = classify(feat, bm, gm, self.sp)
        self.ball_memory[idx], self.goal_memory[idx] = bm, gm
        return out

    def map_poses(self, robot_xy, robot_theta, ball_xy) -> np.ndarray:
        """States of free-standing poses, memory seeded from the true sides (no side effects)."""
        feat = self.features(robot_xy, robot_theta, ball_xy)
        return classify(feat, feat["ball_side"].copy(), feat["goal_side"].copy(), self.sp)


MAPPERS = ("geometric", "vision")


def make_mapper(name: str, n_fields: int, params=None, **options):
    """Mapper by name: "geometric" (exact projection) or "vision" (OpenCV image, core/vision.py).
    options go to the vision mapper (noise, delay_frames, rng)."""
    from .params import Params

    params = params or Params()
    if name == "geometric":
        if options.get("noise") not in (None, "none") or options.get("delay_frames"):
            from .noise import NoisyMapper  # noise and delay wrap any mapper

            base = GeometricMapper(n_fields, params.field, params.camera, params.states)
            return NoisyMapper(base, **options)
        return GeometricMapper(n_fields, params.field, params.camera, params.states)
    if name == "vision":
        from .vision import VisionMapper

        return VisionMapper(n_fields, params, **options)
    raise ValueError(f"unknown mapper {name!r}; choose one of {', '.join(MAPPERS)}")
