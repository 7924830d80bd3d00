"""The least-squares fits the vision mapper measures with (paper 6.2: "a sphere and a rectangle").

* ``fit_circle``: a circle (Kasa) through a region's boundary pixels, without those on
  the image edge: the ball the bottom of the image cuts;
* ``fit_columns``: a line through per-column heights at columns 0..w-1, from two sums
  (closed form, it runs every frame): the goal panel's top edge;
* ``fit_line``: a line through any points (j, t): the top edge of a near panel, where
  only some columns are read.

All in pixels; ``core.perception.measurement`` turns them into features.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

CIRCLE_FIT_OFFSET = 0.47
"measured: a circle fitted through the centres of a disc's boundary pixels is this much (px) smaller."


def fit_circle(m, x, y, w, h, width, half_w):
    """Least-squares circle (Kasa) through the boundary of the region in ``m`` (a mask
    ``width`` px wide, the region's box x, y, w, h), without the points on the image
    edge; (u, v, radius) in px (u from the image centre ``half_w``, v from the mask's
    top), or None if too few points."""
    contours, _ = cv2.findContours(m[y:y + h, x:x + w], cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    p = max(contours, key=len).reshape(-1, 2)  # (x, y) in the crop
    p = p[(p[:, 0] > -x) & (p[:, 0] < width - 1 - x) & (p[:, 1] < m.shape[0] - 1 - y)]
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
    return cx + x + 0.5 - half_w, cy + y + 0.5, math.sqrt(r2) + CIRCLE_FIT_OFFSET


def fit_columns(sums, w: int):
    """Least-squares line (a, b), t ~ a + b j, through heights t at columns j = 0..w-1,
    from ``sums`` = (sum t, sum j t) (closed-form sums over j: this runs every frame)."""
    s_t, s_jt = float(sums[0]), float(sums[1])
    if w == 1:
        return s_t, 0.0
    s_j = w * (w - 1) / 2.0
    s_jj = (w - 1) * w * (2 * w - 1) / 6.0
    b = (w * s_jt - s_j * s_t) / (w * s_jj - s_j * s_j)
    return (s_t - b * s_j) / w, b


def fit_line(j: np.ndarray, t: np.ndarray):
    """Least-squares line through (j, t): (a, b) with t ~ a + b j."""
    if j.shape[0] == 1:
        return float(t[0]), 0.0
    jm, tm = j.mean(), t.mean()
    dj = j - jm
    b = float(np.dot(dj, t - tm) / np.dot(dj, dj))
    return float(tm - b * jm), b
