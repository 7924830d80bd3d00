"""The vision state mapper: from the camera image to one of the 319 states (paper 6.2).

The pipeline of the paper's real robot, on the image ``core.perception.camera`` renders:
RGB -> HSV -> one colour mask per object (red ball, blue goal) -> the region's
extent, area and edges -> the features of ``core.perception.mapper`` (ball centre and
diameter; goal centre, height and orientation) -> the shared ``classify`` with its
lost-into-left/right memory. Only the measurement differs from the geometric
mapper, so where the two disagree the pose lies within a pixel's worth of a class
boundary (tests/test_vision.py checks this; ``agreement`` measures how often).

Partial views use what is known of the shapes ("a sphere and a rectangle", 6.2)
and that the ball rests on the floor, seen by a level camera:

* the ball never reaches above the horizon (its top, 9 cm, is below the 10 cm
  camera), so it is looked for below it. Whole, it is centred at its region's
  centroid and its diameter is the mean of two estimates with independent pixel
  errors: that of a disc of the region's area, and that of a ball on the floor whose
  centre is seen so far below the horizon (radius = r / (camera height - r) times
  that distance). Cut by a side of the image, its rows are still whole, so their
  centroid gives the centre's height and that relation the diameter; the centre is
  a radius in from the uncut edge. Cut by the bottom (a near ball), a circle is
  fitted to its boundary without the points on the image edge.
* the goal, a panel: its part above the horizon can never be hidden by the ball,
  so the panel's sides (hence its centre) and its top edge are measured there. The
  top edge is a straight line; the camera integrates each pixel, so the panel's
  height in every column is read to a fraction of a pixel off the saturation
  (``core.perception.camera``), a line is fitted through those heights and read off at the two
  sides. Below the horizon the panel goes on to the floor in the proportion
  camera height : (goal height - camera height). Where the frame cuts the top edge
  (a near goal), the bottom edge is measured too, in the columns where neither
  the frame nor the ball cuts it.

``measure`` runs this pipeline on any one RGB image. ``features`` (hence ``map``)
draws ``BATCH_FIELDS`` images at a time and measures them together with
``measure_rendered``: the same measurement, vectorised over the batch, with colour
shortcuts that are exact on what ``core.perception.camera`` draws, equal to ``measure`` value
for value (tests/test_vision.py).

Noise and delay (paper 7b, ``core.perception.noise``) are options: ``VisionMapper(n, params,
noise="paper", delay_frames=2, rng=generator)``.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from core.params import Params
from core.perception.camera import GOAL_BLUE, WALL, Camera
from core.perception.mapper import classify, project_features
from core.perception.noise import NoiseModel, store_features

# Colour ranges on the HSV hue (OpenCV units, 0..179), one per region of the image:
# below the horizon are only the floor (hue ~55), the goal (113) and the red ball
# (2-3), so the ball is hue <= BALL_HUE_MAX there; above it are only the wall (94)
# and the goal, so the goal is hue >= GOAL_HUE_MIN there. One channel, two
# thresholds: OpenCV's threshold is several times faster than a 3-channel inRange.
BALL_HUE_MAX = 12
GOAL_HUE_MIN = 104
GOAL_HUE_MAX = 130

BATCH_FIELDS = 64
"chosen: images rendered and measured together (measured: 64 a batch beat 16 and 32 by 15-30%)."
BATCH_MIN = 4
"chosen: below this many poses a call measures image by image (the batch's fixed cost is larger)."
_BALL_MARK = 32768.0           # the per-pixel table's value for a ball pixel (see measure_rendered)

CIRCLE_FIT_OFFSET = 0.47
"measured: a circle fitted through the centres of a disc's boundary pixels is this much (px) smaller."

FEATURE_KEYS = ("ball_seen", "ball_x", "ball_d", "goal_seen", "goal_x", "goal_h", "goal_o")
OUTLINE_KEYS = ("ball_v", "goal_uL", "goal_uR", "goal_tL", "goal_tR", "goal_bL", "goal_bR")


class VisionMapper:
    """Maps N fields to states through their rendered camera images.

    Same interface as ``core.perception.mapper.GeometricMapper``: ``reset(world, idx)``,
    ``map(world, idx=None)``, ``map_poses(...)``, ``features(...)``, ``last_features``.
    ``last_images[i]`` (also ``image(i)``) is the image field i was mapped from in the
    last ``map`` call. Features carry, besides the classify keys, the detected outlines
    (``ball_v``: ball centre below the horizon; ``goal_uL``/``goal_uR``: the sides,
    ``goal_tL``/``goal_tR`` and ``goal_bL``/``goal_bR``: the panel's extent above and
    below the horizon at each side, all in px from the image centre) for ``camera.annotate``.

    ``noise`` (a name of ``core.perception.noise.NOISE_PRESETS`` or a ``NoiseParams``),
    ``delay_frames`` and ``rng`` (a ``numpy.random.Generator``) add the errors of paper 7b.
    """

    name = "vision"

    def __init__(self, n_fields: int, params: Params | None = None, noise=None, delay_frames: int | None = 0,
                 rng: np.random.Generator | None = None):
        cv2.setNumThreads(1)  # 80x60 images: threads cost more than they save
        self.params = params or Params()
        self.n = int(n_fields)
        self.fp, self.cam, self.sp = self.params.field, self.params.camera, self.params.states
        self.camera = Camera(self.params)
        c = self.camera
        self.width, self.height, self.horizon_row = c.width, c.height, c.horizon_row
        self.half_w, self.half_h = c.half_w, c.half_h
        self.goal_ratio = self.cam.height / (self.fp.goal_height - self.cam.height)
        self.ball_floor_ratio = self.fp.ball_radius / (self.cam.height - self.fp.ball_radius)
        self.ball_memory = np.ones(self.n, dtype=np.int8)
        self.goal_memory = np.ones(self.n, dtype=np.int8)
        self.last_features: dict[str, np.ndarray] | None = None
        self.last_images = np.zeros((self.n, self.height, self.width, 3), np.uint8)
        self._scratch = np.empty((self.height, self.width, 3), np.uint8)
        self._batch = np.empty((BATCH_FIELDS, self.height, self.width, 3), np.uint8)
        self._red = np.empty((BATCH_FIELDS * self.height, self.width), np.uint8)
        self._pixel_value = np.empty((BATCH_FIELDS * self.height, self.width), np.float32)
        self._edge_row = np.empty((BATCH_FIELDS, self.width, 3), np.uint8)
        self._edge_hsv = np.empty((BATCH_FIELDS, self.width, 3), np.uint8)
        self._hsv = np.empty((self.height, self.width, 3), np.uint8)
        hr = self.horizon_row
        self._hsv_up, self._hsv_low = self._hsv[:hr], self._hsv[hr:]
        self._hue = np.empty((self.height, self.width), np.uint8)
        self._hue_up, self._hue_low = self._hue[:hr], self._hue[hr:]
        self._ball_mask = np.empty((self.height - hr, self.width), np.uint8)
        self._goal_up = np.empty((hr, self.width), np.uint8)
        self._goal_low = np.empty((self.height - hr, self.width), np.uint8)
        self._cols = np.arange(self.width, dtype=np.float64)
        # calibration of the paint: saturation of the wall and of the panel (core.perception.camera)
        sat_wall, sat_goal = (int(cv2.cvtColor(np.array([[c]], np.uint8), cv2.COLOR_RGB2HSV)[0, 0, 1])
                              for c in (WALL, GOAL_BLUE))
        self._sat_wall_column = sat_wall * hr
        self._per_sat = 1.0 / (sat_goal - sat_wall)
        self._sat_cut = self._sat_wall_column + (hr - 0.02) / self._per_sat  # column cut by the frame top
        self._sum_weights = np.stack([np.ones(self.width), self._cols])  # sum t, sum j t
        # for measure_rendered: the saturation of a pixel (R, G, 200) with R <= G <= 200
        # (every pixel above the horizon) depends on R alone; R > 200 is the ball
        sat_of_red = cv2.cvtColor(np.stack([np.arange(256), np.full(256, 200), np.full(256, 200)], axis=1)
                                  .astype(np.uint8)[:, None, :], cv2.COLOR_RGB2HSV)[:, 0, 1]
        self._pixel_table = np.where(np.arange(256) > 200, _BALL_MARK, sat_of_red).astype(np.float32)[:, None]
        upper = np.arange(self.height) < hr
        self._row_weights = np.stack([upper, ~upper]).astype(np.float32)  # sums above / below the horizon
        self._all_cols = np.ones((self.width, 1), np.float32)
        self._mask = np.empty((self.height - hr, self.width), np.uint8)
        self._col_index = np.arange(self.width)
        self._row_index = np.arange(self.height - hr)
        self.noise = None
        if noise not in (None, "none") or delay_frames:
            self.noise = NoiseModel(self.n, noise, delay_frames, rng, self.cam)

    # ------------------------------------------------------------ measuring
    def measure(self, image: np.ndarray) -> tuple:
        """Features of one RGB image: (ball_seen, ball_x, ball_d, goal_seen, goal_x,
        goal_h, goal_o) followed by the outline values of ``OUTLINE_KEYS``."""
        cv2.cvtColor(image, cv2.COLOR_RGB2HSV, self._hsv)
        cv2.extractChannel(self._hsv, 0, self._hue)
        cv2.threshold(self._hue_low, BALL_HUE_MAX, 255, cv2.THRESH_BINARY_INV, self._ball_mask)
        cv2.threshold(self._hue_up, GOAL_HUE_MIN - 1, 255, cv2.THRESH_BINARY, self._goal_up)
        ball = self._measure_ball()
        goal = self._measure_goal(ball)
        return ball[:3] + goal[:4] + (ball[3],) + goal[4:]

    def _measure_ball(self):
        """(seen, x, d, v, x0, x1): normalised centre, diameter px, centre px below the
        horizon, and the covered columns [x0, x1)."""
        m = self._ball_mask
        x, y, w, h = cv2.boundingRect(m)
        if w == 0:
            return False, 0.0, 0.0, 0.0, 0, 0
        W, H = self.width, m.shape[0]
        side_cut = x == 0 or x + w == W
        bottom_cut = y + h == H
        if not (side_cut or bottom_cut):  # whole (module docstring)
            mo = cv2.moments(m[y:y + h, x:x + w])  # of the 0/255 mask: faster than binaryImage
            m00 = mo["m00"]
            u = x + mo["m10"] / m00 + 0.5 - self.half_w
            v = y + mo["m01"] / m00 + 0.5
            d = math.sqrt(m00 / (255.0 * math.pi)) + self.ball_floor_ratio * v
            return True, u / self.half_w, d, v, x, x + w
        if side_cut and not bottom_cut:
            # the floor relation: better than a circle through the short arc left in view
            mo = cv2.moments(m[y:y + h, x:x + w])
            v = y + mo["m01"] / mo["m00"] + 0.5
            rad = self.ball_floor_ratio * v
            u = (x + w - rad if x == 0 else x + rad) - self.half_w
            return True, u / self.half_w, 2.0 * rad, v, x, x + w
        return (True,) + self._ball_cut_by_bottom(m, x, y, w, h) + (x, x + w)

    def _ball_cut_by_bottom(self, m, x, y, w, h):
        """(x, d, v) of a ball the bottom of the image cuts: a circle through its boundary."""
        fit = self._fit_circle(m, x, y, w, h)
        if fit is not None:
            u, v, rad = fit
            d = 2.0 * rad
        else:  # a sliver: take its box as the disc
            d = float(max(w, h))
            u = (x + w - d / 2.0 if x == 0 else x + d / 2.0) - self.half_w
            v = y + d / 2.0
        return u / self.half_w, d, v

    def _fit_circle(self, m, x, y, w, h):
        """Least-squares circle (Kasa) through the region's boundary, without the
        points on the image edge; (u, v, radius) in px, or None if too few points."""
        contours, _ = cv2.findContours(m[y:y + h, x:x + w], cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not contours:
            return None
        p = max(contours, key=len).reshape(-1, 2)  # (x, y) in the crop
        p = p[(p[:, 0] > -x) & (p[:, 0] < self.width - 1 - x) & (p[:, 1] < m.shape[0] - 1 - y)]
        n = len(p)
        if n < 6:
            return None
        a = np.empty((n, 4))
        a[:, 0] = 1.0
        a[:, 1:3] = p
        a[:, 3] = (a[:, 1:3] ** 2).sum(1)
        (_, sx, sy, sz), (_, sxx, sxy, sxz), (_, _, syy, syz), _ = (a.T @ a).tolist()
        lo, hi = p.min(0).tolist(), p.max(0).tolist()
        if hi[0] - lo[0] < 2 or hi[1] - lo[1] < 2:
            return None
        # x^2 + y^2 + D x + E y + F = 0 by least squares: eliminating F leaves two
        # equations in the sums about the points' mean; the centre is (-D/2, -E/2)
        mx, my = sx / n, sy / n
        sxx, sxy, syy = sxx - sx * mx, sxy - sx * my, syy - sy * my
        sxz, syz = sxz - mx * sz, syz - my * sz
        det = sxx * syy - sxy * sxy
        if det <= 0:
            return None
        cx, cy = (sxz * syy - syz * sxy) / (2.0 * det), (syz * sxx - sxz * sxy) / (2.0 * det)
        r2 = (cx - mx) ** 2 + (cy - my) ** 2 + sz / n - (mx * mx + my * my)  # F = -sz/n + 2 (cx mx + cy my)
        if r2 <= 0:
            return None
        return cx + x + 0.5 - self.half_w, cy + y + 0.5, math.sqrt(r2) + CIRCLE_FIT_OFFSET

    def _measure_goal(self, ball):
        """(seen, x, h, o, uL, uR, tL, tR, bL, bR): see the module docstring."""
        up = self._goal_up
        x, y, w, h = cv2.boundingRect(up)
        if w == 0:
            return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        hr = self.horizon_row
        below = self.height - hr
        # panel height above the horizon in each column, to a fraction of a pixel: the
        # saturation of wall-and-panel pixels is linear in the share the panel covers
        sat = cv2.reduce(self._hsv_up[:, x:x + w], 0, cv2.REDUCE_SUM, dtype=cv2.CV_32S)[0, :, 1]
        if sat.max() < self._sat_cut:
            a, b = _fit_columns(self._sum_weights[:, :w] @ sat, w)
            a, b = (a - self._sat_wall_column) * self._per_sat, b * self._per_sat
        else:  # near: the frame cuts the top edge somewhere; add what the bottom edge says
            heights = (sat - self._sat_wall_column) * self._per_sat
            low = cv2.inRange(self._hue_low, GOAL_HUE_MIN, GOAL_HUE_MAX, self._goal_low)
            counts = cv2.reduce(low[:, x:x + w], 0, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel() / 255.0
            a, b = self._fit_near(counts, x, w, heights, hr - 0.02, ball[4:6] if ball[0] else None)
        tL, tR = a - 0.5 * b, a + (w - 0.5) * b  # at the two side edges
        bL, bR = min(tL * self.goal_ratio, below), min(tR * self.goal_ratio, below)
        tL, tR = min(tL, hr), min(tR, hr)
        hL, hR = tL + bL, tR + bR
        hmax = max(hL, hR)
        uL, uR = x - self.half_w, x + w - self.half_w
        return (True, (uL + uR) / (2.0 * self.half_w), hmax, (hR - hL) / hmax if hmax > 0 else 0.0,
                uL, uR, tL, tR, bL, bR)

    def _fit_near(self, counts, x, w, heights, clip, ball_cols):
        """The top edge of a near panel, (a, b) as in ``_fit_line``, from the columns
        where the frame does not cut it, and from the bottom edge (scaled by the
        panel's proportions) where neither the frame nor the ball cuts that.
        ``counts``: the goal's pixels below the horizon in columns x..x+w-1;
        ``ball_cols``: the ball's columns [x0, x1), or None."""
        below = self.height - self.horizon_row
        ok_bottom = counts < below - 0.5
        if ball_cols is not None:
            j0, j1 = max(ball_cols[0] - x, 0), min(ball_cols[1] - x, w)
            if j1 > j0:
                ok_bottom[j0:j1] = False
        ok_top = heights < clip
        jj = self._cols[:w]
        j = np.concatenate([jj[ok_top], jj[ok_bottom]])
        t = np.concatenate([heights[ok_top], counts[ok_bottom] / self.goal_ratio])
        if j.size == 0:  # cut all along, top and bottom: as tall as the frame
            return float(self.height), 0.0
        if j.min() == j.max():
            return float(t.mean()), 0.0
        return _fit_line(j, t)

    def measure_rendered(self, images: np.ndarray) -> np.ndarray:
        """``measure`` of k images that ``self.camera`` drew, all at once: a (14, k)
        array, one row a key of FEATURE_KEYS + OUTLINE_KEYS, equal to ``measure``
        image by image (tests/test_vision.py checks it value for value).

        ``images`` is a (k, H, W, 3) array, measured BATCH_FIELDS at a time. The same
        measurement, vectorised over the batch, with shortcuts the renderer's colours
        make exact: below the horizon are only the floor (R <= 96, B <= 84), the goal
        (R 30, B 200) and the ball (R 205, B 25), so the ball's hue range is R > 200 and
        the goal's B > 150; above it are only the wall, the panel and their mixes, all
        (R, G, 200) with R < G, whose saturation is a function of R; and the panel is
        filled from its top edge to below the horizon, so its columns are those whose
        last row above the horizon has the goal's hue. One table maps R to that
        saturation, or to ``_BALL_MARK`` for a ball pixel; column and row sums of the
        whole batch are then float32 matrix products (exact: integer sums below 2^24),
        and a sum over at most 80 pixels below the horizon counts its ball pixels as
        its quotient by ``_BALL_MARK`` (the other pixels add at most 80 x 255)."""
        k = images.shape[0]
        if k > BATCH_FIELDS:
            return np.concatenate([self.measure_rendered(images[i:i + BATCH_FIELDS])
                                   for i in range(0, k, BATCH_FIELDS)], axis=1)
        H, W, hr, half_w = self.height, self.width, self.horizon_row, self.half_w
        below = H - hr
        red, value = self._red[:k * H], self._pixel_value[:k * H]
        cv2.extractChannel(images.reshape(k * H, W, 3), 0, red)
        cv2.LUT(red, self._pixel_table, value)
        value = value.reshape(k, H, W)
        col_sums = self._row_weights @ value                              # (k, 2, W)
        sat = col_sums[:, 0].astype(np.float64)                           # above the horizon
        ball_cols = np.floor(col_sums[:, 1].astype(np.float64) / _BALL_MARK)  # ball pixels a column
        ball_rows = np.floor((value[:, hr:] @ self._all_cols)[:, :, 0].astype(np.float64) / _BALL_MARK)
        edge, edge_hsv = self._edge_row[:k], self._edge_hsv[:k]
        np.copyto(edge, images[:, hr - 1])
        cv2.cvtColor(edge, cv2.COLOR_RGB2HSV, edge_hsv)
        goal_cols = edge_hsv[:, :, 0] >= GOAL_HUE_MIN
        out = np.zeros((len(FEATURE_KEYS) + len(OUTLINE_KEYS), k))
        cols = self._col_index

        # the ball: its box, and the moments of the crop as cv2.moments gives them
        in_col, in_row = ball_cols > 0, ball_rows > 0
        ball_seen = in_col.any(1)
        x0, x1 = in_col.argmax(1), W - in_col[:, ::-1].argmax(1)
        y0, y1 = in_row.argmax(1), below - in_row[:, ::-1].argmax(1)
        count = ball_cols.sum(1)
        m00 = 255.0 * count
        with np.errstate(divide="ignore", invalid="ignore"):
            v = y0 + 255.0 * (ball_rows @ self._row_index - y0 * count) / m00 + 0.5
            u_whole = x0 + 255.0 * (ball_cols @ cols - x0 * count) / m00 + 0.5 - half_w
        rad = self.ball_floor_ratio * v
        side_cut = (x0 == 0) | (x1 == W)
        u = np.where(side_cut, np.where(x0 == 0, x1 - rad, x0 + rad) - half_w, u_whole)
        ball_x = u / half_w
        d = np.where(side_cut, 2.0 * rad, np.sqrt(m00 / (255.0 * math.pi)) + rad)
        bottom_cut = ball_seen & (y1 == below)
        if bottom_cut.any():
            m, box = self._mask, np.stack([x0, y0, x1 - x0, y1 - y0], axis=1).tolist()
            for i in np.flatnonzero(bottom_cut).tolist():
                cv2.threshold(red[i * H + hr:(i + 1) * H], 200, 255, cv2.THRESH_BINARY, m)
                ball_x[i], d[i], v[i] = self._ball_cut_by_bottom(m, *box[i])
        out[0] = ball_seen
        out[[1, 2, 7]] = np.where(ball_seen, np.stack([ball_x, d, v]), 0.0)

        # the goal: _measure_goal's line through the column heights
        goal_seen = goal_cols.any(1)
        g0, g1 = goal_cols.argmax(1), W - goal_cols[:, ::-1].argmax(1)
        w = g1 - g0
        span_sat = np.where((cols >= g0[:, None]) & (cols < g1[:, None]), sat, 0.0)
        s_t = span_sat.sum(1)
        s_jt = span_sat @ cols - g0 * s_t
        s_j = w * (w - 1) / 2.0
        s_jj = (w - 1) * w * (2 * w - 1) / 6.0
        with np.errstate(divide="ignore", invalid="ignore"):
            b = np.where(w > 1, (w * s_jt - s_j * s_t) / (w * s_jj - s_j * s_j), 0.0)
            a = np.where(w > 1, (s_t - b * s_j) / w, s_t)
        a, b = (a - self._sat_wall_column) * self._per_sat, b * self._per_sat
        near = goal_seen & (span_sat.max(1) >= self._sat_cut)  # the frame cuts the top edge
        if near.any():
            spans = np.stack([g0, w, ball_seen, x0, x1], axis=1).tolist()
            for i in np.flatnonzero(near).tolist():
                x, wi, ball_in_view, bx0, bx1 = spans[i]
                counts = np.add.reduce(images[i, hr:, x:x + wi, 2] > 150, axis=0, dtype=np.float64)
                heights = (span_sat[i, x:x + wi] - self._sat_wall_column) * self._per_sat
                a[i], b[i] = self._fit_near(counts, x, wi, heights, hr - 0.02, (bx0, bx1) if ball_in_view else None)
        tL, tR = a - 0.5 * b, a + (w - 0.5) * b
        bL, bR = np.minimum(tL * self.goal_ratio, below), np.minimum(tR * self.goal_ratio, below)
        tL, tR = np.minimum(tL, hr), np.minimum(tR, hr)
        hL, hR = tL + bL, tR + bR
        hmax = np.maximum(hL, hR)
        with np.errstate(divide="ignore", invalid="ignore"):
            o = np.where(hmax > 0, (hR - hL) / hmax, 0.0)
        uL, uR = g0 - half_w, g1 - half_w
        out[3] = goal_seen
        out[[4, 5, 6, 8, 9, 10, 11, 12, 13]] = np.where(
            goal_seen, np.stack([(uL + uR) / (2.0 * half_w), hmax, o, uL, uR, tL, tR, bL, bR]), 0.0)
        return out

    # ------------------------------------------------------------- features
    def features(self, robot_xy, robot_theta, ball_xy, image_rows=None) -> dict[str, np.ndarray]:
        """Render and measure every pose (N fields or free-standing poses), BATCH_FIELDS
        at a time. With ``image_rows`` (one index per pose) the images are kept in
        ``last_images``."""
        robot_xy = np.atleast_2d(np.asarray(robot_xy, dtype=float))
        ball_xy = np.atleast_2d(np.asarray(ball_xy, dtype=float))
        robot_theta = np.atleast_1d(np.asarray(robot_theta, dtype=float))
        n = robot_xy.shape[0]
        keys = FEATURE_KEYS + OUTLINE_KEYS
        table = np.empty((len(keys), n))
        draw, background = self.camera.draw, self.camera.background
        rl, tl, bl = robot_xy.tolist(), robot_theta.tolist(), ball_xy.tolist()
        keep = None if image_rows is None else np.asarray(image_rows)
        # fields 0..n-1 in order (map() of all fields): draw straight into last_images
        direct = keep is not None and n > 0 and np.array_equal(keep, np.arange(keep[0], keep[0] + n))
        for i0 in range(0, n, BATCH_FIELDS):
            i1 = min(i0 + BATCH_FIELDS, n)
            images = self.last_images[keep[i0]:keep[i0] + i1 - i0] if direct else self._batch[:i1 - i0]
            np.copyto(images, background)
            for j, i in enumerate(range(i0, i1)):
                draw(images[j], rl[i], tl[i], bl[i])
            if i1 - i0 >= BATCH_MIN:
                table[:, i0:i1] = self.measure_rendered(images)
            else:
                for j in range(i1 - i0):
                    table[:, i0 + j] = self.measure(images[j])
            if keep is not None and not direct:
                self.last_images[keep[i0:i1]] = images
        return {k: (table[j] != 0.0) if k.endswith("_seen") else table[j] for j, k in enumerate(keys)}

    # --------------------------------------------------------------- mapper
    def reset(self, world, idx) -> None:
        """Seed the lost-side memory of fields idx from where the objects really are
        (as ``GeometricMapper.reset``), and clear their delay line."""
        idx = np.atleast_1d(np.asarray(idx))
        truth = project_features(world.robot_xy[idx], world.robot_theta[idx], world.ball_xy[idx],
                                 self.fp, self.cam, self.sp)
        self.ball_memory[idx] = truth["ball_side"]
        self.goal_memory[idx] = truth["goal_side"]
        if self.noise is not None:
            self.noise.reset(idx)

    def map(self, world, idx=None) -> np.ndarray:
        """States of all fields (or of fields idx) from their camera images; updates memory."""
        sel = np.arange(self.n) if idx is None else np.atleast_1d(np.asarray(idx))
        feat = self.features(world.robot_xy[sel], world.robot_theta[sel], world.ball_xy[sel], image_rows=sel)
        bm, gm = self.ball_memory[sel], self.goal_memory[sel]
        if self.noise is not None:
            out, feat = self.noise.states(feat, None if idx is None else sel, bm, gm, self.sp)
        else:
            out = classify(feat, bm, gm, self.sp)
        self.ball_memory[sel], self.goal_memory[sel] = bm, gm
        self.last_features = store_features(self.last_features, feat, None if idx is None else sel, self.n)
        return out

    def map_poses(self, robot_xy, robot_theta, ball_xy) -> np.ndarray:
        """States of free-standing poses, memory seeded from the true sides, no noise, no side effects."""
        feat = self.features(robot_xy, robot_theta, ball_xy)
        truth = project_features(robot_xy, robot_theta, ball_xy, self.fp, self.cam, self.sp)
        return classify(feat, truth["ball_side"].copy(), truth["goal_side"].copy(), self.sp)

    def image(self, i: int = 0) -> np.ndarray:
        """The camera image field i was last mapped from."""
        return self.last_images[i]


def _fit_columns(sums, w: int):
    """Least-squares line (a, b), t ~ a + b j, through heights t at columns j = 0..w-1,
    from ``sums`` = (sum t, sum j t) (closed-form sums over j: this runs every frame)."""
    s_t, s_jt = float(sums[0]), float(sums[1])
    if w == 1:
        return s_t, 0.0
    s_j = w * (w - 1) / 2.0
    s_jj = (w - 1) * w * (2 * w - 1) / 6.0
    b = (w * s_jt - s_j * s_t) / (w * s_jj - s_j * s_j)
    return (s_t - b * s_j) / w, b


def _fit_line(j: np.ndarray, t: np.ndarray):
    """Least-squares line through (j, t): (a, b) with t ~ a + b j."""
    if j.shape[0] == 1:
        return float(t[0]), 0.0
    jm, tm = j.mean(), t.mean()
    dj = j - jm
    b = float(np.dot(dj, t - tm) / np.dot(dj, dj))
    return float(tm - b * jm), b
