"""Pictures made from a snapshot, shared by the viser GUI and the HTTP API: the robot's
camera view (with the detected ball and goal outlined and the mapped state written on
it), Q(s, .) as bars, and the Q-table as an 11 x 29 heatmap (ball x goal sub-states).

The camera image comes from ``core.perception.camera.render_camera`` and the outlines from the
vision mapper's measurement of that image (``core.perception.vision``), i.e. what the robot's
image processing detects; while those modules are missing a plain placeholder is drawn.
"""
from __future__ import annotations

import threading

import numpy as np

from core.params import Params
from core.spaces import states as S
from core.spaces.actions import ACTION_LABELS

_lock = threading.Lock()  # the vision measurement reuses scratch buffers
_measurers: dict = {}


def _cv2():
    import cv2

    return cv2


def camera_image(robot_xy, robot_theta, ball_xy, params: Params) -> np.ndarray:
    """The robot's view, RGB uint8 (height_px x width x 3)."""
    try:
        from core.perception.camera import render_camera
    except ImportError:
        return placeholder_image(params)
    return render_camera(np.asarray(robot_xy, float), float(robot_theta), np.asarray(ball_xy, float), params)


def placeholder_image(params: Params) -> np.ndarray:
    cam = params.camera
    img = np.full((cam.height_px, cam.width, 3), 90, np.uint8)
    img[cam.height_px // 2:] = (40, 120, 40)
    return img


def detect(image: np.ndarray, params: Params) -> dict | None:
    """Features and outlines of ball and goal as the vision mapper measures them in image."""
    try:
        from core.perception.measurement import FEATURE_KEYS, OUTLINE_KEYS
        from core.perception.vision import VisionMapper
    except ImportError:
        return None
    with _lock:
        m = _measurers.get(params)
        if m is None:
            m = _measurers[params] = VisionMapper(1, params)
        values = m.measure(image)
    return dict(zip(FEATURE_KEYS + OUTLINE_KEYS, values))


def camera_view(snapshot, params: Params, scale: int = 4, image: np.ndarray | None = None) -> np.ndarray:
    """Enlarged camera image of field 0 with the detections outlined and the state label
    (``image``: the already rendered camera image of this snapshot)."""
    if image is None:
        image = camera_image(snapshot.robot_xy, snapshot.robot_theta, snapshot.ball_xy, params)
    features = snapshot.features if snapshot.features and "ball_v" in snapshot.features else detect(image, params)
    text = f"{S.LABELS[snapshot.state]}"
    if snapshot.action >= 0:
        text += f"  {ACTION_LABELS[snapshot.action]}"
    try:
        from core.perception.camera import annotate
    except ImportError:
        annotate = None
    if annotate is not None:
        return annotate(image, features, text, scale=scale)
    cv2 = _cv2()
    h, w = image.shape[:2]
    big = cv2.resize(image, (w * scale, h * scale), interpolation=cv2.INTER_NEAREST)
    out = np.vstack([big, np.full((14, w * scale, 3), 20, np.uint8)])
    cv2.putText(out, text + " (placeholder)", (3, h * scale + 11), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                (240, 240, 240), 1, cv2.LINE_AA)
    return out


def png(image: np.ndarray) -> bytes:
    """RGB uint8 -> PNG bytes."""
    cv2 = _cv2()
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(image[..., ::-1]))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


# ------------------------------------------------------------------ Q pictures
BAR_COLOUR = (120, 140, 170)
CHOSEN_COLOUR = (255, 150, 30)
BEST_EDGE = (255, 255, 255)


def q_bars(q_row, chosen: int, width: int = 360, height: int = 150) -> np.ndarray:
    """Q(s, a) for the 9 actions as bars; the action in flight is orange, the greedy one
    has a white outline."""
    cv2 = _cv2()
    q_row = np.asarray(q_row, dtype=float)
    img = np.full((height, width, 3), 28, np.uint8)
    top, bottom, left = 16, height - 18, 6
    slot = (width - 2 * left) / len(q_row)
    hi = max(float(q_row.max()), 1e-9)
    lo = min(float(q_row.min()), 0.0)
    span = hi - lo
    zero_y = int(bottom - (0 - lo) / span * (bottom - top))
    best = int(np.argmax(q_row))
    for a, v in enumerate(q_row):
        x0 = int(left + a * slot + 3)
        x1 = int(left + (a + 1) * slot - 3)
        y = int(bottom - (v - lo) / span * (bottom - top))
        colour = CHOSEN_COLOUR if a == chosen else BAR_COLOUR
        cv2.rectangle(img, (x0, min(y, zero_y)), (x1, max(y, zero_y)), colour, -1)
        if a == best and v > 0:
            cv2.rectangle(img, (x0, min(y, zero_y)), (x1, max(y, zero_y)), BEST_EDGE, 1)
        cv2.putText(img, ACTION_LABELS[a], (x0 + 4, height - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.38,
                    (255, 255, 255) if a == chosen else (200, 200, 200), 1, cv2.LINE_AA)
        cv2.putText(img, f"{v:.3g}", (x0, max(top - 4, min(y, zero_y) - 3)), cv2.FONT_HERSHEY_SIMPLEX, 0.3,
                    (220, 220, 220), 1, cv2.LINE_AA)
    cv2.line(img, (left, zero_y), (width - left, zero_y), (90, 90, 90), 1)
    return img


CELL = 12
MARGIN_LEFT, MARGIN_TOP, MARGIN_BOTTOM = 44, 26, 20


def q_heatmap(q: np.ndarray, action: int | None = None, lem_mask=None, current: int | None = None) -> np.ndarray:
    """max_a Q (or Q(., action)) laid out as 11 ball sub-states (rows) x 29 goal sub-states
    (columns); the states of the current LEM set outlined in white, the current state in
    magenta."""
    cv2 = _cv2()
    values = q.max(axis=1) if action is None else q[:, action]
    grid = values.reshape(S.N_BALL, S.N_GOAL)
    hi = max(float(grid.max()), 1e-9)
    lo = min(float(grid.min()), 0.0)
    norm = ((grid - lo) / (hi - lo) * 255).astype(np.uint8)
    colours = cv2.applyColorMap(norm, cv2.COLORMAP_VIRIDIS)[..., ::-1]  # BGR -> RGB
    cells = np.repeat(np.repeat(colours, CELL, axis=0), CELL, axis=1)
    h, w = S.N_BALL * CELL, S.N_GOAL * CELL
    img = np.full((MARGIN_TOP + h + MARGIN_BOTTOM, MARGIN_LEFT + w + 8, 3), 28, np.uint8)
    img[MARGIN_TOP:MARGIN_TOP + h, MARGIN_LEFT:MARGIN_LEFT + w] = cells

    def cell_box(s):
        b, g = divmod(int(s), S.N_GOAL)
        x, y = MARGIN_LEFT + g * CELL, MARGIN_TOP + b * CELL
        return (x, y), (x + CELL - 1, y + CELL - 1)

    if lem_mask is not None:  # the outline of the set: cell edges between a member and a non-member
        inside = np.pad(np.asarray(lem_mask, bool).reshape(S.N_BALL, S.N_GOAL), 1)
        for b, g in zip(*np.nonzero(inside[1:-1, 1:-1])):
            x0, y0 = MARGIN_LEFT + g * CELL, MARGIN_TOP + b * CELL
            x1, y1 = x0 + CELL - 1, y0 + CELL - 1
            if not inside[b, g + 1]:
                cv2.line(img, (x0, y0), (x1, y0), (255, 255, 255), 1)
            if not inside[b + 2, g + 1]:
                cv2.line(img, (x0, y1), (x1, y1), (255, 255, 255), 1)
            if not inside[b + 1, g]:
                cv2.line(img, (x0, y0), (x0, y1), (255, 255, 255), 1)
            if not inside[b + 1, g + 2]:
                cv2.line(img, (x1, y0), (x1, y1), (255, 255, 255), 1)
    if current is not None:
        p0, p1 = cell_box(current)
        cv2.rectangle(img, (p0[0] - 1, p0[1] - 1), (p1[0] + 1, p1[1] + 1), (255, 0, 255), 2)
    font = cv2.FONT_HERSHEY_SIMPLEX
    for b in range(S.N_BALL):
        cv2.putText(img, S.ball_label(b), (2, MARGIN_TOP + b * CELL + 10), font, 0.28, (210, 210, 210), 1,
                    cv2.LINE_AA)
    for k, name in enumerate(S.POSITIONS):  # goal position blocks of 9 (size x orientation)
        x = MARGIN_LEFT + k * 9 * CELL
        cv2.putText(img, f"goal {name}", (x + 2, MARGIN_TOP - 14), font, 0.3, (210, 210, 210), 1, cv2.LINE_AA)
        for j, size in enumerate(S.SIZES):
            cv2.putText(img, size, (x + j * 3 * CELL + 12, MARGIN_TOP - 3), font, 0.28, (170, 170, 170), 1,
                        cv2.LINE_AA)
        if k:
            cv2.line(img, (x, MARGIN_TOP - 12), (x, MARGIN_TOP + h), (28, 28, 28), 1)
    cv2.putText(img, "lost", (MARGIN_LEFT + 27 * CELL - 2, MARGIN_TOP - 3), font, 0.26, (170, 170, 170), 1,
                cv2.LINE_AA)
    what = "max_a Q" if action is None else f"Q(s, {ACTION_LABELS[action]})"
    cv2.putText(img, f"{what}: 0 .. {hi:.3g}   white: LEM set   magenta: now", (2, MARGIN_TOP + h + 14), font,
                0.32, (220, 220, 220), 1, cv2.LINE_AA)
    return img
