"""The 3-D scene in viser: the field of paper 6.1 with its lines, the blue goal, the red
ball, the robot with its camera frustum (showing what the camera sees), a fading
trail of the robot's last three seconds, and the LEM start sets drawn on the floor with
the current stage named. World frame: the field's, z up, metres.

The start sets are sets of image states (paper 5.2, 6.1), so they are drawn where they
fall for a robot that faces the goal with the ball just in front of it:

* ``lem-goal-size``: every floor point coloured by the goal's size seen from there
  (S_1 Near, S_2 Middle, S_3 Far), the current set bright, the others faint;
* ``lem-ball-position``: in front of the robot (drawn with it), where the ball would be
  seen at the centre (S_1) or on a side (S_2) of the image.

``FieldScene(server, params)`` adds everything once; ``update(snapshot, image)`` moves
it (call it inside ``server.atomic()``).
"""
from __future__ import annotations

import math

import numpy as np
import viser
import viser.transforms as tf

from core.learning.lem import SET_WORDS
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
SET_COLOURS = np.array([[255, 214, 80], [80, 200, 255], [235, 120, 255]], np.uint8)  # S_1, S_2, S_3
SET_BRIGHT = 0.7  # the current set's colour over the floor's
SET_FAINT = 0.28  # the other sets' 
SET_GRID = 0.05  # m between the points that draw a set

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
        self.server_scene = scene
        scene.set_up_direction("+z")
        # from behind the own goal line, high enough that the whole field and the goal show in a
        # 4:3 to 16:9 view; viser's panel is minimised in a corner (app/gui.py), clear of the field
        server.initial_camera.position = CAMERA_POSITION
        server.initial_camera.look_at = CAMERA_LOOK_AT
        server.initial_camera.fov = math.radians(CAMERA_FOV_DEG)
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
        self.stage_label = scene.add_label("/lem/label", "", position=(0.0, -fp.half - 0.22, 0.02),
                                           anchor="top-center")
        self.show_sets = True
        self._sets_key = None
        self._set_points: dict[str, tuple] = {}
        self.sets = None

    def _set_geometry(self, curriculum: str):
        """(points (N, 3), set index per point (0-based; -1 none), in the robot's frame?) of a curriculum."""
        if curriculum not in self._set_points:
            self._set_points[curriculum] = start_set_points(curriculum, self.params)
        return self._set_points[curriculum]

    def update_sets(self, curriculum: str, stage: int, stages: int, converged: bool = False) -> None:
        """Draw the curriculum's start sets (the current one bright) and name the stage."""
        key = (curriculum, stage, self.show_sets)
        if key == self._sets_key:
            return
        self._sets_key = key
        if self.sets is not None:
            self.sets.remove()
            self.sets = None
        if stages == 0:
            self.stage_label.text = "no curriculum: attempts start anywhere"
            return
        words = SET_WORDS.get(curriculum, ())
        what = words[stage - 1] if stage - 1 < len(words) else ""
        self.stage_label.text = (f"LEM stage {stage}/{stages}: attempts start in S{stage} ({what})"
                                 + (", converged" if converged else ""))
        if not self.show_sets:
            return
        points, which, attached = self._set_geometry(curriculum)
        keep = which >= 0
        colours = SET_COLOURS[which[keep] % len(SET_COLOURS)].astype(float)
        mix = np.where(which[keep] == stage - 1, SET_BRIGHT, SET_FAINT)[:, None]
        colours = colours * mix + np.array(FLOOR_GREEN, float) * (1 - mix)
        name = "/robot/sets" if attached else "/lem/sets"
        self.sets = self.server_scene.add_point_cloud(name, points[keep], colours.astype(np.uint8),
                                                      point_size=SET_GRID * 0.9, point_shape="square",
                                                      point_shading="flat")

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
        lr = snapshot.learner
        self.update_sets(snapshot.settings["curriculum"], lr["stage"], lr["stages"], lr["converged"])


CAMERA_POSITION = (0.0, -3.05, 2.95)
CAMERA_LOOK_AT = (0.0, 0.0, 0.0)
CAMERA_FOV_DEG = 55.0  # vertical; viser's default is 75


def start_set_points(curriculum: str, params: Params, grid: float = SET_GRID):
    """Floor points of a curriculum's start sets: (points (N, 3), set index per point or -1,
    drawn with the robot). goal-size: field points, the robot there facing the goal centre
    with the ball 0.25 m ahead; ball-position: points ahead of a robot that faces the goal
    from 1.2 m, in its own frame, by where a ball there is seen."""
    from core.learning.lem import state_sets
    from core.perception.mapper import GeometricMapper

    fp = params.field
    mapper = GeometricMapper(1, fp, params.camera, params.states)
    sets = state_sets(curriculum)
    if "goal-size" in curriculum:
        r = fp.half - 0.15
        g = np.arange(-r, r + 1e-9, grid)
        x, y = (a.ravel() for a in np.meshgrid(g, g))
        robot = np.stack([x, y], 1)
        theta = np.arctan2(fp.half - y, 0.0 - x)
        ball = robot + 0.25 * np.stack([np.cos(theta), np.sin(theta)], 1)
        attached = False
        points = np.stack([x, y, np.full_like(x, 0.004)], 1)
    else:
        ahead = np.arange(0.3, 2.2, grid)
        side = np.arange(-1.6, 1.6 + 1e-9, grid)
        fwd, left = (a.ravel() for a in np.meshgrid(ahead, side))
        origin = np.array([0.0, fp.half - 1.2 - 1.5])
        theta = np.full(len(fwd), np.pi / 2)  # facing +y, the goal
        robot = np.tile(origin, (len(fwd), 1))
        ball = origin + np.stack([-left, fwd], 1)  # the robot's left is -x when it faces +y
        attached = True
        points = np.stack([fwd, left, np.full_like(fwd, 0.004)], 1)
    state = mapper.map_poses(robot, theta, ball)
    which = np.full(len(state), -1)
    if "ball-position" in curriculum:  # only where the ball is seen: sides vs centre of the image
        comp = S.substate_components(state)
        which[comp["ball_pos"] == S.CENTRE] = 0
        which[(comp["ball_pos"] >= 0) & (comp["ball_pos"] != S.CENTRE)] = 1
    else:
        for k, m in enumerate(sets):
            which[m[state]] = k
    return points.astype(np.float32), which, attached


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
