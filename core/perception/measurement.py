"""The vision mapper's measurement: from one camera image to ball and goal features (paper 6.2).

The pipeline of the paper's real robot, on the image ``core.perception.camera`` renders:
RGB -> HSV -> one colour mask per object (red ball, blue goal) -> the region's
extent, area and edges -> the features of ``core.perception.mapper`` (ball centre and
diameter; goal centre, height and orientation). ``core.perception.vision`` maps these
to states.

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

``ImageMeasurer.measure`` runs this pipeline on any one RGB image;
``measure_rendered`` measures a batch of images at once: the same measurement,
vectorised over the batch, with colour shortcuts that are exact on what
``core.perception.camera`` draws, equal to ``measure`` value for value
(tests/test_vision.py). The fits are in ``core.perception.fitting``.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from core.params import Params
from core.perception.camera import GOAL_BLUE, WALL, Camera
from core.perception.fitting import fit_circle, fit_columns, fit_line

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
_BALL_MARK = 32768.0           # the per-pixel table's value for a ball pixel (see measure_rendered)

FEATURE_KEYS = ("ball_seen", "ball_x", "ball_d", "goal_seen", "goal_x", "goal_h", "goal_o")
OUTLINE_KEYS = ("ball_v", "goal_uL", "goal_uR", "goal_tL", "goal_tR", "goal_bL", "goal_bR")


class ImageMeasurer:
    """Measures camera images that ``self.camera`` draws (or any RGB image of its size):
    ``measure`` one at a time, ``measure_rendered`` a batch. Features carry, besides the
    classify keys (``FEATURE_KEYS``), the detected outlines (``OUTLINE_KEYS``: ``ball_v``:
    ball centre below the horizon; ``goal_uL``/``goal_uR``: the sides, ``goal_tL``/``goal_tR``
    and ``goal_bL``/``goal_bR``: the panel's extent above and below the horizon at each
    side, all in px from the image centre) for ``camera.annotate``."""

    def __init__(self, params: Params | None = None):
        cv2.setNumThreads(1)  # 80x60 images: threads cost more than they save
        self.params = params or Params()
        self.fp, self.cam = self.params.field, self.params.camera
        self.camera = Camera(self.params)
        c = self.camera
        self.width, self.height, self.horizon_row = c.width, c.height, c.horizon_row
        self.half_w, self.half_h = c.half_w, c.half_h
        self.goal_ratio = self.cam.height / (self.fp.goal_height - self.cam.height)
        self.ball_floor_ratio = self.fp.ball_radius / (self.cam.height - self.fp.ball_radius)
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
        # what __init__ builds from the parameters: scratch buffers (some of them views of
        # others, which a pickle or a deepcopy would cut loose), tables and the camera
        self._derived = set(self.__dict__) - {"params"}

    def __getstate__(self) -> dict:
        """The plain state: the parameters and what subclasses hold; the derived buffers
        are rebuilt by ``__setstate__``, so they come back attached to each other."""
        return {k: v for k, v in self.__dict__.items() if k not in self._derived and k != "_derived"}

    def __setstate__(self, state: dict) -> None:
        ImageMeasurer.__init__(self, state["params"])
        self.__dict__.update(state)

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
        fit = fit_circle(m, x, y, w, h, self.width, self.half_w)
        if fit is not None:
            u, v, rad = fit
            d = 2.0 * rad
        else:  # a sliver: take its box as the disc
            d = float(max(w, h))
            u = (x + w - d / 2.0 if x == 0 else x + d / 2.0) - self.half_w
            v = y + d / 2.0
        return u / self.half_w, d, v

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
            a, b = fit_columns(self._sum_weights[:, :w] @ sat, w)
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
        """The top edge of a near panel, (a, b) as in ``fit_line``, from the columns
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
        return fit_line(j, t)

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
