"""The field from above, drawn with OpenCV (for render() and trajectory pictures)."""
from __future__ import annotations

import math

import numpy as np

from core.params import Params


def draw_field(robot_xy, robot_theta, ball_xy, params: Params | None = None, size: int = 320,
               trail=None, trails=None) -> np.ndarray:
    """RGB uint8 picture: green field, white lines, blue goal, red ball, grey robot with
    its 36-degree view wedge; ``trail`` (list of (x, y)) or ``trails`` (list of such) drawn."""
    import cv2

    p = params or Params()
    fp = p.field
    margin = 20
    scale = (size - 2 * margin) / fp.field_size

    def px(x, y):
        return int(round(margin + (x + fp.half) * scale)), int(round(margin + (fp.half - y) * scale))

    img = np.full((size, size, 3), (40, 120, 40), np.uint8)
    cv2.rectangle(img, px(-fp.half, fp.half), px(fp.half, -fp.half), (255, 255, 255), 1)
    g = fp.goal_width / 2
    cv2.rectangle(img, px(-g, fp.half + 0.08), px(g, fp.half), (30, 60, 230), -1)
    for tr in ([trail] if trail else []) + list(trails or []):
        pts = [px(x, y) for x, y in tr]
        for a, b in zip(pts, pts[1:]):
            cv2.line(img, a, b, (250, 230, 90), 1, cv2.LINE_AA)
    rx, ry = float(robot_xy[0]), float(robot_xy[1])
    th = float(robot_theta)
    half_fov = math.radians(p.camera.fov_deg) / 2
    for s in (-1, 1):
        end = (rx + 0.8 * math.cos(th + s * half_fov), ry + 0.8 * math.sin(th + s * half_fov))
        cv2.line(img, px(rx, ry), px(*end), (200, 200, 200), 1, cv2.LINE_AA)
    hl, hw = fp.robot_length / 2, fp.robot_width / 2
    c, s_ = math.cos(th), math.sin(th)
    corners = [(rx + c * dx - s_ * dy, ry + s_ * dx + c * dy) for dx, dy in ((-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw))]
    cv2.fillConvexPoly(img, np.array([px(*q) for q in corners], np.int32), (170, 170, 170))
    cv2.line(img, px(rx, ry), px(rx + c * hl, ry + s_ * hl), (20, 20, 20), 2)
    cv2.circle(img, px(float(ball_xy[0]), float(ball_xy[1])), max(2, int(fp.ball_radius * scale)), (230, 30, 30), -1,
               cv2.LINE_AA)
    return img
