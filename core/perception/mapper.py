"""State mappers: from what the camera sees to one of the 319 states (paper 4.1a).

A mapper turns the robot's view into *features*, the image quantities the paper's
state discrimination uses (Section 6.2: positions and sizes of ball and goal, and the
goal's orientation), and ``classify`` turns features into sub-states with the class
thresholds of ``StateParams``. Both mappers share ``classify`` and the memory of the
side an object was last seen on (the lost-into-left/right states, paper 4.1a and 7b-4),
so they differ only in how the features are measured:

* ``GeometricMapper`` projects the true ball and goal through the pinhole camera;
* the vision mapper (core/perception/vision.py) measures them in a rendered OpenCV image.

Features, per field (image x is normalised to [-1, 1], left negative):

``ball_seen``, ``ball_x`` (centre), ``ball_d`` (diameter, px);
``goal_seen``, ``goal_x`` (centre of the visible part), ``goal_h`` (image height of
the goal's taller visible side, px, clipped by the frame), ``goal_o`` (relative height
difference of its right and left visible sides: the nearer side looks taller).
"""
from __future__ import annotations

import numpy as np

from core.params import CameraParams, FieldParams, StateParams
from core.spaces import states as S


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


class _Projection:
    """Raw pinhole quantities of ball and goal for N fields, from ``_project``. Rows stack
    the objects so that one array operation serves both: ``seen`` and ``size`` have row 0
    for the ball (size: image radius, px) and row 1 for the goal (size: height of its
    taller visible side, px); ``goal_u``/``goal_h`` hold image x and height of the visible
    part's left and right ends; ``lateral`` the camera x of ball, left and right post.
    Entries of objects not seen may hold anything (even inf or nan): every user masks them."""

    __slots__ = ("seen", "size", "ball_u", "goal_u", "goal_h", "lateral", "heights_positive")

    def sides(self) -> np.ndarray:
        """(2, N) int8: the true side (-1 left, +1 right) of ball and goal (their lateral x)."""
        lat = self.lateral
        side = np.empty((2, lat.shape[1]))
        side[0] = lat[0]
        np.add(lat[1], lat[2], out=side[1])
        return 1 - 2 * (side < 0).view(np.int8)


def _project(robot_xy, theta, ball_xy, fp: FieldParams, cam: CameraParams, sp: StateParams,
             heading=None) -> _Projection:
    """Exact pinhole projection of ball and goal (vectorised over N fields).

    ``heading``: (cos theta, sin theta) when the caller has them already (core/sim/world.py).
    Values of unseen objects are not guarded (no np.where): they are masked later, which
    keeps the array operations per call few. Call it under
    ``np.errstate(divide="ignore", invalid="ignore")``."""
    n = len(theta)
    f = cam.focal_px
    half_w, half_h = cam.width / 2.0, cam.height_px / 2.0
    k = cam.tan_half_fov
    c, s = (np.cos(theta), np.sin(theta)) if heading is None else heading
    if cam.forward_offset:
        cx = robot_xy[:, 0] + cam.forward_offset * c
        cy = robot_xy[:, 1] + cam.forward_offset * s
    else:  # x + 0 * cos = x: the camera sits on the robot centre
        cx, cy = robot_xy[:, 0], robot_xy[:, 1]
    raw = _Projection()

    # floor points relative to the camera, rows: ball, left post, right post of the goal
    # (a blue panel goal_width x goal_height on the top line)
    g = fp.goal_width / 2.0
    dx, dy = np.empty((3, n)), np.empty((3, n))
    np.subtract(ball_xy[:, 0], cx, out=dx[0])
    np.subtract(-g, cx, out=dx[1])
    np.subtract(g, cx, out=dx[2])
    np.subtract(ball_xy[:, 1], cy, out=dy[0])
    np.subtract(fp.half, cy, out=dy[1])
    dy[2] = dy[1]
    # camera lateral x = rel . (sin, -cos), depth z = rel . (cos, sin)
    lateral = dx * s - dy * c
    depth = dx * c + dy * s
    raw.lateral = lateral
    raw.seen = np.empty((2, n), dtype=bool)
    raw.size = np.empty((2, n))

    # ball: a sphere of radius r resting on the floor; its image is (nearly) a disc.
    r = fp.ball_radius
    bz = depth[0]
    inv_z = 1.0 / bz  # meaningful where the ball is in front (bz > near + r)
    u = f * lateral[0] * inv_z
    rad = np.multiply(f * r, inv_z, out=raw.size[0])
    v = f * (cam.height - r) * inv_z  # below the horizon, px
    vis_w = np.minimum(u + rad, half_w) - np.maximum(u - rad, -half_w)
    ball_seen = np.greater(bz, cam.near + r, out=raw.seen[0])
    ball_seen &= vis_w >= sp.min_visible_px
    ball_seen &= v - rad < half_h
    raw.ball_u = u

    # goal: clip the floor segment between its posts (t = 0 left, 1 right) to the view
    # wedge z >= near, |x| <= k z (Liang-Barsky; rows of gv: the three half-planes, then
    # the value at either post: g0 + t (g1 - g0) <= 0 inside)
    x, z = lateral[1:], depth[1:]
    kz = k * z
    gv = np.empty((3, 2, n))
    np.subtract(cam.near, z, out=gv[0])     # near - z <= 0
    np.subtract(x, kz, out=gv[1])           # x - k z <= 0
    np.negative(x, out=gv[2])
    gv[2] -= kz                             # -x - k z <= 0
    g0 = gv[:, 0]
    d = gv[:, 1] - g0
    t_star = -g0 / d
    entering = d < 0
    t = np.empty((2, n))  # t_lo, t_hi
    np.maximum.reduce(np.where(entering, t_star, 0.0), axis=0, initial=0.0, out=t[0])
    # d >= 0: d > 0 lowers t_hi; d == 0 leaves it (g0 <= 0: -g0/0 is +inf or nan, which
    # fmin skips) or makes the segment empty (g0 > 0: -inf)
    np.fmin.reduce(np.where(entering, 1.0, t_star), axis=0, initial=1.0, out=t[1])
    goal_seen = np.greater(t[1], t[0], out=raw.seen[1])
    xt = x[0] + t * (x[1] - x[0])
    zt = np.maximum(z[0] + t * (z[1] - z[0]), cam.near)
    u12 = f * xt / zt
    top = fp.goal_height - cam.height  # goal top above the camera, m
    h12 = np.minimum(f * top / zt, half_h)
    h12 += np.minimum(f * cam.height / zt, half_h)
    # seen from the field, the world's left post is on the image's left (u1 < u2)
    goal_seen &= (u12[1] - u12[0]) >= sp.min_visible_px
    np.maximum(h12[0], h12[1], out=raw.size[1])
    raw.goal_u, raw.goal_h = u12, h12
    raw.heights_positive = top > 0 and cam.height > 0 and f > 0  # both terms of h12 > 0 at finite z
    return raw


def _as_poses(robot_xy, robot_theta, ball_xy):
    return (np.asarray(robot_xy, dtype=float).reshape(-1, 2), np.asarray(robot_theta, dtype=float).reshape(-1),
            np.asarray(ball_xy, dtype=float).reshape(-1, 2))


def project_features(robot_xy, robot_theta, ball_xy, fp: FieldParams, cam: CameraParams,
                     sp: StateParams) -> dict[str, np.ndarray]:
    """Exact pinhole features of ball and goal for poses (vectorised over N fields)."""
    half_w = cam.width / 2.0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        raw = _project(*_as_poses(robot_xy, robot_theta, ball_xy), fp, cam, sp)
        ball_seen, goal_seen = raw.seen[0].copy(), raw.seen[1].copy()
        (u1, u2), (h1, h2), hmax = raw.goal_u, raw.goal_h, raw.size[1]
        ball_side, goal_side = raw.sides()
        return {
            "ball_seen": ball_seen,
            "ball_x": np.where(ball_seen, raw.ball_u / half_w, 0.0),
            "ball_d": np.where(ball_seen, 2.0 * raw.size[0], 0.0),
            "goal_seen": goal_seen,
            "goal_x": np.where(goal_seen, (u1 + u2) / (2.0 * half_w), 0.0),
            "goal_h": np.where(goal_seen, hmax, 0.0),
            "goal_o": np.where(goal_seen, (h2 - h1) / np.where(hmax > 0, hmax, 1.0), 0.0),
            # the true side of each object, used only to seed the lost-side memory at a reset
            "ball_side": ball_side.copy(),
            "goal_side": goal_side.copy(),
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


_BLOCK = 4096  # poses projected at once when many are mapped (start pools): temporaries stay small

_LOST_LEFT = np.array([[S.BALL_LOST_LEFT], [S.GOAL_LOST_LEFT]], dtype=np.uint8)  # right: one more


def _classify_projection(raw: _Projection, memory: np.ndarray, sp: StateParams, cam: CameraParams) -> np.ndarray:
    """``classify(features)`` straight from a ``_Projection``, ball and goal in the rows of
    one array: the same features (ball_x = u / half_w, ...) against the same limits, so
    the same states; ``memory`` (2, N) int8, rows ball and goal, is updated in place
    (tests/test_mapper.py holds this equal to ``classify``)."""
    half_w = cam.width / 2.0
    split = sp.position_split
    u8 = np.uint8
    seen = raw.seen
    pos = np.empty(seen.shape)  # image x of ball and goal, normalised
    np.divide(raw.ball_u, half_w, out=pos[0])
    np.add(raw.goal_u[0], raw.goal_u[1], out=pos[1])
    pos[1] /= 2.0 * half_w
    # position (x >= -split) + (x > split), then size (s < near) + (s < far), where the
    # ball's diameter 2 r is compared as r against halved limits (exact)
    code = (pos >= -split).view(u8) + (pos > split).view(u8)
    code *= 3
    code += (raw.size < np.array([[sp.ball_near_px / 2.0], [sp.goal_near_px]])).view(u8)
    code += (raw.size < np.array([[sp.ball_far_px / 2.0], [sp.goal_far_px]])).view(u8)
    # the goal's orientation: relative height difference of its right and left sides
    h1, h2 = raw.goal_h
    hmax = raw.size[1]
    if raw.heights_positive:  # then every seen goal has hmax > 0: no guard needed
        orient = (h2 - h1) / hmax
    else:
        orient = (h2 - h1) / np.where(hmax > 0, hmax, 1.0)
    goal = code[1]
    goal *= 3
    goal += (orient >= -sp.orientation_split).view(u8)
    goal += (orient > sp.orientation_split).view(u8)
    # the side each object was last seen on (paper 4.1a): right unless x < 0; lost objects
    # take the lost-into-left/right state of their memory. Blends (a + m (b - a), m in
    # {0, 1}; uint8 wraps around exactly) instead of masked copies, which are slower.
    side = 2 * (pos >= 0).view(np.int8) - 1
    side -= memory
    side *= seen.view(np.int8)
    memory += side
    lost = (memory >= 0).view(u8) + _LOST_LEFT
    lost -= code
    lost *= ~seen
    code += lost
    state = code[0].astype(np.int64)
    state *= S.N_GOAL
    state += goal
    return state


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
        self._memory = np.ones((2, n_fields), dtype=np.int8)  # rows: ball, goal (one classify step)
        self.ball_memory, self.goal_memory = self._memory  # views: change them in place only
        self._last_features: dict[str, np.ndarray] | None = None
        self._last_poses = None  # the poses of the last full map(), projected again on demand

    @property
    def last_features(self) -> dict[str, np.ndarray] | None:
        """Features of every field at the last full ``map(world)``, computed when first asked
        for (the dashboard reads field 0 now and then; training never does)."""
        if self._last_poses is not None:
            self._last_features = self.features(*self._last_poses)
            self._last_poses = None
        return self._last_features

    def features(self, robot_xy, robot_theta, ball_xy):
        return project_features(robot_xy, robot_theta, ball_xy, self.fp, self.cam, self.sp)

    def _states(self, robot_xy, robot_theta, ball_xy, memory, heading=None, seed_memory=False):
        """States of poses; updates ``memory`` (2, N), seeded first from the true sides if asked."""
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            raw = _project(robot_xy, robot_theta, ball_xy, self.fp, self.cam, self.sp, heading)
            if seed_memory:
                memory[...] = raw.sides()
            return _classify_projection(raw, memory, self.sp, self.cam)

    def reset(self, world, idx) -> None:
        idx = np.atleast_1d(np.asarray(idx))
        feat = self.features(world.robot_xy[idx], world.robot_theta[idx], world.ball_xy[idx])
        self.ball_memory[idx] = feat["ball_side"]
        self.goal_memory[idx] = feat["goal_side"]

    def map(self, world, idx=None) -> np.ndarray:
        """States of all fields (or of fields idx); updates their lost-side memory."""
        if idx is None:
            self._last_poses = (world.robot_xy.copy(), world.robot_theta.copy(), world.ball_xy.copy())
            return self._states(world.robot_xy, world.robot_theta, world.ball_xy, self._memory, world.heading())
        idx = np.atleast_1d(np.asarray(idx))
        memory = self._memory[:, idx]
        out = self._states(*_as_poses(world.robot_xy[idx], world.robot_theta[idx], world.ball_xy[idx]), memory)
        self._memory[:, idx] = memory
        return out

    def reset_and_map(self, world, idx) -> np.ndarray:
        """``reset(world, idx)`` then ``map(world, idx)`` with one projection."""
        idx = np.atleast_1d(np.asarray(idx))
        memory = np.empty((2, len(idx)), dtype=np.int8)
        out = self._states(*_as_poses(world.robot_xy[idx], world.robot_theta[idx], world.ball_xy[idx]), memory,
                           seed_memory=True)
        self._memory[:, idx] = memory
        return out

    def map_poses(self, robot_xy, robot_theta, ball_xy) -> np.ndarray:
        """States of free-standing poses, memory seeded from the true sides (no side effects)."""
        return self.start_states(robot_xy, robot_theta, ball_xy)[0]

    def start_states(self, robot_xy, robot_theta, ball_xy) -> tuple[np.ndarray, np.ndarray]:
        """(states, memory (2, N) int8) that ``reset_and_map`` gives fields placed at these
        poses: start situations drawn in bulk are mapped in bulk (core/learning/fieldsim.py)."""
        robot_xy, robot_theta, ball_xy = _as_poses(robot_xy, robot_theta, ball_xy)
        n = len(robot_theta)
        memory = np.empty((2, n), dtype=np.int8)
        states = np.empty(n, dtype=np.int64)
        for i in range(0, n, _BLOCK):  # blocks that stay in the cache (the same values)
            j = slice(i, i + _BLOCK)
            states[j] = self._states(robot_xy[j], robot_theta[j], ball_xy[j], memory[:, j], seed_memory=True)
        return states, memory

    def states_with(self, robot_xy, robot_theta, ball_xy, memory, heading=None) -> np.ndarray:
        """States of poses against a lost-side memory (2, N) int8 the caller holds, updated in
        place: ``map(world, idx)`` for fields whose poses and memory live apart (the vector
        environment's fields in flight, core/learning/vector_fields.py)."""
        return self._states(robot_xy, robot_theta, ball_xy, memory, heading)

    def memory_of(self, idx) -> np.ndarray:
        """A copy of the lost-side memory (2, len(idx)) of fields idx (``set_memory`` puts it back)."""
        return self._memory[:, idx]

    def set_memory(self, idx, memory) -> None:
        """Set the lost-side memory (2, len(idx)) of fields idx, e.g. from ``start_states``."""
        self._memory[:, idx] = memory
