"""The 3-D scene in viser: the field of paper 6.1 with its lines, the blue goal, the red
ball, the robot with its camera frustum (showing what the camera sees), and a fading
trail of the robot's last three seconds. World frame: the field's, z up, metres.

``FieldScene(server, params)`` adds everything once; ``update(snapshot, image)`` moves
it (call it inside ``server.atomic()``).
"""
from __future__ import annotations

import math

import numpy as np
import viser
import viser.transforms as tf

from core.params import Params
from core.spaces import states as S

FLOOR_GREEN = (46, 120, 52)
LINE_WHITE = (245, 245, 245)
GOAL_BLUE = (30, 60, 230)
BALL_RED = (220, 30, 30)
ROBOT_GREY = (170, 170, 175)
TRAIL_HEAD = np.array([255, 220, 60])
TRAIL_TAIL = np.array([46, 120, 52])  # fades into the floor
ROBOT_HEIGHT = 0.22  # chosen: the paper gives the robot's footprint, not its height

# camera axes (x right, y down, z forward) in the robot's frame (x forward, y left, z up)
_CAMERA_IN_ROBOT = tf.SO3.from_matrix(np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]))


def field_lines(half: float, circle_r: float = 0.3, n_circle: int = 48) -> np.ndarray:
    """(N, 2, 3) segments: the border, the halfway line and the centre circle."""
    c = [(-half, -half), (half, -half), (half, half), (-half, half)]
    segs = [(c[i], c[(i + 1) % 4]) for i in range(4)]
    segs.append(((-half, 0.0), (half, 0.0)))
    ang = np.linspace(0, 2 * math.pi, n_circle + 1)
    pts = np.stack([circle_r * np.cos(ang), circle_r * np.sin(ang)], axis=1)
    segs += [(tuple(pts[i]), tuple(pts[i + 1])) for i in range(n_circle)]
    out = np.zeros((len(segs), 2, 3), np.float32)
    for i, (a, b) in enumerate(segs):
        out[i, 0, :2], out[i, 1, :2] = a, b
    out[..., 2] = 0.003
    return out


def heading_wxyz(theta: float) -> np.ndarray:
    return tf.SO3.from_z_radians(float(theta)).wxyz


class FieldScene:
    def __init__(self, server: viser.ViserServer, params: Params | None = None):
        self.params = p = params or Params()
        fp, cam = p.field, p.camera
        scene = server.scene
        scene.set_up_direction("+z")
        # from behind the own goal line, shifted so the field clears the GUI panel on the right
        server.initial_camera.position = (0.8, -2.7, 2.3)
        server.initial_camera.look_at = (0.8, 0.3, 0.0)
        scene.add_box("/field/floor", color=FLOOR_GREEN, dimensions=(fp.field_size + 0.6, fp.field_size + 0.6, 0.01),
                      position=(0.0, 0.0, -0.006))
        scene.add_line_segments("/field/lines", field_lines(fp.half), LINE_WHITE, thickness=0.025)
        depth = 0.06
        scene.add_box("/field/goal", color=GOAL_BLUE, dimensions=(fp.goal_width, depth, fp.goal_height),
                      position=(0.0, fp.half + depth / 2, fp.goal_height / 2))
        self.ball = scene.add_icosphere("/ball", radius=fp.ball_radius, color=BALL_RED,
                                        position=(0.0, 0.5, fp.ball_radius))
        self.robot = scene.add_frame("/robot", show_axes=False, position=(0.0, 0.0, 0.0))
        scene.add_box("/robot/body", color=ROBOT_GREY, dimensions=(fp.robot_length, fp.robot_width, ROBOT_HEIGHT),
                      position=(0.0, 0.0, ROBOT_HEIGHT / 2))
        scene.add_box("/robot/front", color=(40, 40, 40), dimensions=(0.03, fp.robot_width * 0.9, 0.05),
                      position=(fp.robot_length / 2, 0.0, 0.04))
        vfov = 2.0 * math.atan(math.tan(math.radians(cam.fov_deg) / 2) * cam.height_px / cam.width)
        self.frustum = scene.add_camera_frustum(
            "/robot/camera", fov=vfov, aspect=cam.width / cam.height_px, scale=0.35, color=(255, 220, 60),
            thickness=0.008, wxyz=_CAMERA_IN_ROBOT.wxyz,
            position=(fp.robot_length / 2 + cam.forward_offset, 0.0, ROBOT_HEIGHT + 0.02))
        self.trail = scene.add_line_segments("/trail", np.zeros((1, 2, 3), np.float32), TRAIL_HEAD, thickness=0.02)
        self.label = scene.add_label("/robot/label", "", position=(0.0, 0.0, ROBOT_HEIGHT + 0.25),
                                     anchor="bottom-center")

    def update(self, snapshot, image: np.ndarray | None = None) -> None:
        fp = self.params.field
        x, y = (float(v) for v in snapshot.robot_xy)
        self.robot.position = (x, y, 0.0)
        self.robot.wxyz = heading_wxyz(snapshot.robot_theta)
        bx, by = (float(v) for v in snapshot.ball_xy)
        self.ball.position = (bx, by, fp.ball_radius)
        if image is not None:
            self.frustum.image = image
        self.trail.points, self.trail.colors = trail_segments(snapshot.trail)
        self.label.text = S.LABELS[snapshot.state]


def trail_segments(trail) -> tuple[np.ndarray, np.ndarray]:
    """The trail as (N, 2, 3) segments whose colour fades from the floor to yellow."""
    pts = np.asarray(trail, dtype=np.float32).reshape(-1, 2)
    if len(pts) < 2:
        pts = np.zeros((2, 2), np.float32)
    seg = np.zeros((len(pts) - 1, 2, 3), np.float32)
    seg[:, 0, :2], seg[:, 1, :2] = pts[:-1], pts[1:]
    seg[..., 2] = 0.01
    k = np.linspace(0.0, 1.0, len(pts))[:, None]
    col = (TRAIL_TAIL + (TRAIL_HEAD - TRAIL_TAIL) * k).astype(np.uint8)
    colours = np.stack([col[:-1], col[1:]], axis=1)
    return seg, colours
