"""Write docs/camera_frame.png: one rendered camera frame beside its mapped state.

    python scripts/camera_frame.py [--out docs/camera_frame.png]
"""
from __future__ import annotations

import argparse
import math

import cv2
import numpy as np

from core.params import Params
from core.perception.camera import annotate, render_camera
from core.perception.mapper import GeometricMapper
from core.perception.vision import VisionMapper
from core.sim.world import World
from core.spaces import states as S


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="docs/camera_frame.png")
    args = ap.parse_args()
    params = Params()
    world = World(1)
    # robot left of the goal's axis, ball ahead and a little to the right
    world.place(0, (-0.5, 0.2), math.radians(70), (-0.25, 0.75))
    vision, geo = VisionMapper(1, params), GeometricMapper(1)
    vision.reset(world, [0]); geo.reset(world, [0])
    s_vis, s_geo = int(vision.map(world)[0]), int(geo.map(world)[0])
    img = render_camera(world.robot_xy[0], world.robot_theta[0], world.ball_xy[0], params)
    feats = {k: v[0] for k, v in vision.last_features.items()} if vision.last_features else None
    big = annotate(img, feats, f"vision {S.label(s_vis)}")
    raw = cv2.resize(img, (big.shape[1], big.shape[0]), interpolation=cv2.INTER_NEAREST)
    pad = np.full((big.shape[0], 12, 3), 255, np.uint8)
    both = np.concatenate([raw, pad, big], axis=1)
    cv2.imwrite(args.out, cv2.cvtColor(both, cv2.COLOR_RGB2BGR))
    print(f"vision state {S.label(s_vis)}; geometric state {S.label(s_geo)}; wrote {args.out}")


if __name__ == "__main__":
    main()
