"""The robot's eye: the pinhole camera of ``CameraParams`` drawn with OpenCV.

The camera sits ``height`` above the robot centre, looks along the heading and is
level (paper 6.1: mounted horizontally), so the horizon is always the middle image
row. It sees, back to front:

* a pale wall above the horizon and the green floor, lighter towards the horizon,
  below it (with a level camera they never move: one precomputed background);
* the goal, a **blue panel** ``goal_width`` x ``goal_height`` standing on the top
  line. Blue, because the paper painted its goal blue and its ball red (6.2) so
  that one hue range in HSV picks each out; blue is far in hue from both the red
  ball and the green floor, and the wall is unsaturated. A flat panel, not a framed
  net, because its image is one convex quadrilateral with vertical sides, so the
  goal's size and orientation (paper 4.1a, Fig 2) are the heights of its two
  visible sides, and its shape ("a rectangle", 6.2) lets the vision mapper measure
  them even when the ball hides part of the panel;
* the red ball, drawn as the disc the geometric mapper uses (core/perception/mapper.py:
  centre ``f x / z``, ``f (h - r) / z`` below the horizon, radius ``f r / z``).
  The exact image of a sphere is an ellipse at most ~5% wider at the 18-degree
  edge of the view; drawing the same disc keeps one camera model for both mappers.

Clipping is the geometric mapper's: the goal's floor segment is clipped to the
view wedge and the near plane (so a goal partly out of frame keeps its true,
frame-clipped side heights), the ball is not drawn within ``near`` of the camera,
and OpenCV clips everything to the frame. Occlusion is painter's order: the ball
is always in front of the goal, unless it has gone behind the goal plane.

Pixels are sampled at their centres: a pixel shows an object when its centre lies
inside the object's image. OpenCV's polygon fill also paints the pixels its edge
lines touch (half a pixel more on every side), so ``render`` pulls every edge in
by that half pixel; then a mask's areas and column heights are unbiased.
The goal's top edge is the one place where a pixel's worth matters: a far goal's
two sides differ by about one pixel in height, which is its orientation (Fig 2).
A real camera integrates light over each pixel, so there the edge pixel of every
column is drawn with the share of its area the panel covers (the exact box
filter), whenever the edge is flat enough to cross at most ``AA_MAX_RUNS`` rows
(steeper edges climb enough pixels for their hard staircase to give the slope).

``annotate`` draws what the vision mapper detected on an enlarged copy of an image,
for the dashboard.
"""
from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from core.params import CameraParams, FieldParams, Params

# colours (RGB) of the scene; see the module docstring for why blue and red
BALL_RED = (205, 40, 25)      # hue 5 deg, saturated: one HSV range [0, 12] in OpenCV units
GOAL_BLUE = (30, 70, 200)     # hue 226 deg
FLOOR_NEAR = (62, 118, 52)    # green carpet, darker in front of the robot
FLOOR_FAR = (96, 140, 84)     # and hazier towards the horizon
WALL = (170, 196, 200)        # pale grey-cyan wall: hue 188 deg, saturation 0.15, outside both colour ranges
# WALL and GOAL_BLUE share their largest channel (B = 200), so the HSV saturation of
# a pixel that mixes them is linear in the mix: the vision mapper reads the goal's
# sub-pixel top edge off the saturation channel.

AA_MAX_RUNS = 8
"chosen: the goal's top edge is antialiased when it crosses at most this many pixel rows."
_RAMP_STEPS = 8192            # resolution of the precomputed wall-to-blue colour ramp
_RAMP_PAD = 64

_SHIFT = 8                     # fixed-point bits of the OpenCV drawing calls (1/256 px)
_ONE = 1 << _SHIFT
_DISC_VERTICES = 32
_DISC_RADIUS_STEPS = 64       # the disc polygon is tabulated for radii in 1/64 px steps ...
_DISC_MAX_RADIUS = 32         # ... up to this radius (px)


def _gradient(rows: int, width: int, c0, c1) -> np.ndarray:
    t = np.linspace(0.0, 1.0, rows)[:, None]
    col = (1 - t) * np.asarray(c0, float) + t * np.asarray(c1, float)
    return np.repeat(np.round(col).astype(np.uint8)[:, None, :], width, axis=1)


class Camera:
    """Pinhole projection and rendering of one robot's view (an 80x60 RGB image by default)."""

    def __init__(self, params: Params | None = None):
        params = params or Params()
        self.fp: FieldParams = params.field
        self.cam: CameraParams = params.camera
        cam = self.cam
        if cam.tilt_deg != 0.0:
            raise ValueError("the camera is level (paper 6.1); tilt_deg must be 0")
        if cam.height_px % 2:
            raise ValueError("height_px must be even: the horizon is the line between the two middle rows")
        self.width, self.height = int(cam.width), int(cam.height_px)
        self.f = cam.focal_px
        self.k = cam.tan_half_fov
        self.half_w = self.width / 2.0
        self.half_h = self.height / 2.0
        self.horizon_row = self.height // 2
        top_rows = self.horizon_row
        self.background = np.concatenate([
            np.full((top_rows, self.width, 3), WALL, np.uint8),
            _gradient(self.height - top_rows, self.width, FLOOR_FAR, FLOOR_NEAR),
        ])
        # colour of a wall pixel a share alpha of which the panel covers, alpha = (i - pad) / steps
        alpha = np.clip((np.arange(_RAMP_STEPS + 1 + 2 * _RAMP_PAD) - _RAMP_PAD) / _RAMP_STEPS, 0.0, 1.0)
        self._ramp = np.round(np.asarray(WALL, float) + alpha[:, None] * (np.subtract(GOAL_BLUE, WALL))
                              ).astype(np.uint8)
        n = _DISC_VERTICES
        ang = (np.arange(n) + 0.5) * (2 * math.pi / n)
        unit = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        # equal-area polygon for the disc, pulled in by OpenCV's half-pixel inflation
        # (measured: a radial 0.5 px leaves the mask area unbiased, mean over sub-pixel centres)
        self._disc_unit = unit * math.sqrt(math.pi / (0.5 * n * math.sin(2 * math.pi / n)))
        self._disc_fixed = self._disc_unit * _ONE
        self._disc_origin = (0.5 - self.half_w, 0.5 - self.half_h)  # as (cx, cy) below, without u, v
        # the disc's vertices about its centre, pulled in by OpenCV's half-pixel
        # inflation, in fixed point, for radii in steps of 1/_DISC_RADIUS_STEPS px
        radii = np.arange(_DISC_MAX_RADIUS * _DISC_RADIUS_STEPS + 1) / _DISC_RADIUS_STEPS
        self._disc_table = np.rint(self._disc_fixed[None] * np.maximum(radii - 0.5, 0.0)[:, None, None]
                                   ).astype(np.int32)
        self._disc_pts = np.zeros((_DISC_VERTICES, 2), np.int32)
        self._quad = np.zeros((4, 2), np.int32)
        fp, cam = self.fp, self.cam
        self._offset, self._near, self._r = cam.forward_offset, cam.near, fp.ball_radius
        self._f_ball_drop = self.f * (cam.height - fp.ball_radius)
        self._goal_half, self._goal_y = fp.goal_width / 2.0, fp.half
        self._f_top = self.f * (fp.goal_height - cam.height)
        self._f_cam = self.f * cam.height

    # ------------------------------------------------------------- geometry
    def project(self, robot_xy, robot_theta, ball_xy):
        """The two objects' images for one pose, in pixels from the image centre
        (u right, v down from the horizon), by the same clipping as
        ``core.perception.mapper.project_features``.

        Returns ``(ball, goal)``: ``ball`` is ``(u, v, radius)`` or None when the ball
        is behind the near plane; ``goal`` is ``(uL, uR, zL, zR)`` of the visible
        (wedge-clipped) goal segment, left to right, or None."""
        th = float(robot_theta)
        c, s = math.cos(th), math.sin(th)
        cx = float(robot_xy[0]) + self._offset * c
        cy = float(robot_xy[1]) + self._offset * s
        f, near, k, r = self.f, self._near, self.k, self._r
        dx, dy = float(ball_xy[0]) - cx, float(ball_xy[1]) - cy
        bz = dx * c + dy * s
        ball = None
        if bz > near + r:
            ball = (f * (dx * s - dy * c) / bz, self._f_ball_drop / bz, f * r / bz)

        # the goal's floor segment a..q, clipped to z >= near and |x| <= k z (Liang-Barsky)
        dy = self._goal_y - cy
        dx = -self._goal_half - cx
        ax, az = dx * s - dy * c, dx * c + dy * s
        dx = self._goal_half - cx
        qx, qz = dx * s - dy * c, dx * c + dy * s
        t_lo, t_hi = 0.0, 1.0
        for g0, d in ((near - az, az - qz), (ax - k * az, (qx - ax) - k * (qz - az)),
                      (-ax - k * az, (ax - qx) - k * (qz - az))):
            # keep g0 + t d <= 0
            if d > 0:
                t = -g0 / d
                if t < t_hi:
                    t_hi = t
            elif d < 0:
                t = -g0 / d
                if t > t_lo:
                    t_lo = t
            elif g0 > 0:
                t_hi = -1.0
        if t_hi <= t_lo:
            return ball, None
        z1 = az + t_lo * (qz - az)
        z2 = az + t_hi * (qz - az)
        z1 = z1 if z1 > near else near
        z2 = z2 if z2 > near else near
        u1 = f * (ax + t_lo * (qx - ax)) / z1
        u2 = f * (ax + t_hi * (qx - ax)) / z2
        return ball, ((u1, u2, z1, z2) if u1 <= u2 else (u2, u1, z2, z1))

    # ------------------------------------------------------------ rendering
    def render(self, robot_xy, robot_theta, ball_xy, out: np.ndarray | None = None) -> np.ndarray:
        """RGB uint8 image (height_px, width, 3) of one pose; drawn into ``out`` if given."""
        img = out if out is not None else np.empty((self.height, self.width, 3), np.uint8)
        np.copyto(img, self.background)
        self.draw(img, robot_xy, robot_theta, ball_xy)
        return img

    def draw(self, img: np.ndarray, robot_xy, robot_theta, ball_xy) -> None:
        """Draw goal and ball of one pose onto ``img``, which holds ``background``
        (a batch fills many images' backgrounds in one copy)."""
        ball, goal = self.project(robot_xy, robot_theta, ball_xy)
        ball_behind_goal = float(ball_xy[1]) > self.fp.half
        if ball is not None and ball_behind_goal:
            self._draw_ball(img, ball)
        if goal is not None:
            self._draw_goal(img, goal)
        if ball is not None and not ball_behind_goal:
            self._draw_ball(img, ball)

    def _draw_goal(self, img, goal) -> None:
        uL, uR, zL, zR = goal
        # columns whose centres lie on the panel; its sides are vertical, so these are exact
        cl = math.ceil(uL + self.half_w - 0.5)
        cr = math.floor(uR + self.half_w - 0.5)
        if cr < cl:
            return
        yc = self.half_h - 0.5  # OpenCV y of the horizon (pixel-centre coordinates)
        tL, tR = yc - self._f_top / zL, yc - self._f_top / zR
        bL, bR = yc + self._f_cam / zL, yc + self._f_cam / zR
        span = uR - uL
        xl, xr = cl - self.half_w + 0.5, cr - self.half_w + 0.5  # back to centred u
        if span > 1e-9:
            wl, wr = (xl - uL) / span, (xr - uL) / span
        else:
            wl = wr = 0.0
        t1, t2 = tL + wl * (tR - tL), tL + wr * (tR - tL)
        b1, b2 = bL + wl * (bR - bL), bL + wr * (bR - bL)
        dcol = max(cr - cl, 1)
        inset_t = 0.5 * max(1.0, abs(t2 - t1) / dcol)
        inset_b = 0.5 * max(1.0, abs(b2 - b1) / dcol)
        q = self._quad
        q[0, 0] = q[3, 0] = cl * _ONE
        q[1, 0] = q[2, 0] = cr * _ONE
        q[0, 1] = round((t1 + inset_t) * _ONE)
        q[1, 1] = round((t2 + inset_t) * _ONE)
        q[2, 1] = round((b2 - inset_b) * _ONE)
        q[3, 1] = round((b1 - inset_b) * _ONE)
        cv2.fillConvexPoly(img, q, GOAL_BLUE, cv2.LINE_8, _SHIFT)
        slope = (t2 - t1) / dcol
        if abs(slope) <= 1.0 and abs(math.floor(t2 + 0.5) - math.floor(t1 + 0.5)) < AA_MAX_RUNS:
            self._antialias_top(img, cl, cr, t1, slope)

    def _antialias_top(self, img, cl, cr, t1, slope) -> None:
        """Give the edge pixel of every column cl..cr the colour of its covered share.

        The edge is y(c) = t1 + slope (c - cl) (OpenCV pixel-centre rows); its pixel in
        column c is row p = floor(y + 1/2), covered from y down to p + 1/2: a share
        p + 1/2 - y. Along a run of columns with the same p the share is linear in c,
        so each run is one strided slice of the colour ramp."""
        ramp, steps, pad = self._ramp, _RAMP_STEPS, _RAMP_PAD
        stride = -round(slope * steps)
        c = cl
        while c <= cr:
            y = t1 + slope * (c - cl)
            p = math.floor(y + 0.5)
            if slope > 0:
                end = cl + math.ceil((p + 0.5 - t1) / slope) - 1
            elif slope < 0:
                end = cl + math.floor((p - 0.5 - t1) / slope)
            else:
                end = cr
            end = min(max(end, c), cr)
            if 0 <= p < self.horizon_row:
                i0 = pad + round((p + 0.5 - y) * steps)
                n = end - c + 1
                if stride == 0:
                    img[p, c:end + 1] = ramp[i0]
                else:
                    stop = i0 + stride * n
                    img[p, c:end + 1] = ramp[i0:stop if stop >= 0 else None:stride]
            c = end + 1

    def _draw_ball(self, img, ball) -> None:
        u, v, rad = ball
        if abs(u) - rad > self.half_w + 1 or v - rad > self.half_h + 1:
            return
        ox, oy = self._disc_origin
        centre = (round((u - ox) * _ONE), round((v - oy) * _ONE))
        k = round(rad * _DISC_RADIUS_STEPS)
        if k < len(self._disc_table):
            pts = np.add(self._disc_table[k], centre, out=self._disc_pts, casting="unsafe")
        else:  # nearer than any ball in front of the bumper
            pts = np.rint(self._disc_fixed * (rad - 0.5) + centre).astype(np.int32)
        cv2.fillConvexPoly(img, pts, BALL_RED, cv2.LINE_8, _SHIFT)


@functools.lru_cache(maxsize=8)
def camera_for(params: Params) -> Camera:
    """One Camera per parameter set (Params is frozen, hence hashable)."""
    return Camera(params)


def render_camera(robot_xy, robot_theta, ball_xy, params: Params | None = None,
                  out: np.ndarray | None = None) -> np.ndarray:
    """The robot's view of one pose as an RGB uint8 image (height_px x width x 3)."""
    return camera_for(params or Params()).render(robot_xy, robot_theta, ball_xy, out)


def annotate(image: np.ndarray, features: dict | None = None, state_label: str | None = None,
             scale: int = 4, index: int = 0) -> np.ndarray:
    """An enlarged copy of a camera image with the detected ball (circle) and goal
    (outline of its visible part) drawn over it and the mapped state written below.

    ``features`` is a mapper's ``last_features``; field ``index`` is drawn. The
    vision mapper's features carry the detected outlines (``ball_v``, ``goal_uL`` ...);
    for features without them only the centres are marked."""
    h, w = image.shape[:2]
    big = cv2.resize(image, (w * scale, h * scale), interpolation=cv2.INTER_NEAREST)
    band = 14
    out = np.vstack([big, np.full((band, w * scale, 3), 20, np.uint8)])
    half_w, half_h = w / 2.0, h / 2.0

    def px(u, v):
        return int(round((u + half_w) * scale)), int(round((v + half_h) * scale))

    def get(key):
        val = features.get(key) if features else None
        return None if val is None else float(np.atleast_1d(val)[index])

    if features is not None and get("goal_seen"):
        if get("goal_uL") is not None:
            uL, uR = get("goal_uL"), get("goal_uR")
            pts = [px(uL, -get("goal_tL")), px(uR, -get("goal_tR")),
                   px(uR, get("goal_bR")), px(uL, get("goal_bL"))]
            cv2.polylines(out, [np.array(pts, np.int32)], True, (255, 255, 0), 1, cv2.LINE_AA)
        else:
            x = px(get("goal_x") * half_w, 0)[0]
            cv2.line(out, (x, 0), (x, h * scale // 2), (255, 255, 0), 1, cv2.LINE_AA)
    if features is not None and get("ball_seen"):
        u = get("ball_x") * half_w
        rad = get("ball_d") / 2.0
        if get("ball_v") is not None:
            cv2.circle(out, px(u, get("ball_v")), max(1, int(round(rad * scale))), (255, 255, 0), 1, cv2.LINE_AA)
        else:
            x = px(u, 0)[0]
            cv2.line(out, (x, h * scale // 2), (x, h * scale - 1), (255, 255, 0), 1, cv2.LINE_AA)
    if state_label:
        cv2.putText(out, state_label, (3, h * scale + band - 3), cv2.FONT_HERSHEY_SIMPLEX,
                    0.35, (240, 240, 240), 1, cv2.LINE_AA)
    return out
