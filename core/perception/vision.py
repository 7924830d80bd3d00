"""The vision state mapper: from the camera image to one of the 319 states (paper 6.2).

The pipeline of the paper's real robot, on the image ``core.perception.camera`` renders:
RGB -> HSV -> one colour mask per object (red ball, blue goal) -> the region's
extent, area and edges -> the features of ``core.perception.mapper`` (ball centre and
diameter; goal centre, height and orientation) -> the shared ``classify`` with its
lost-into-left/right memory. Only the measurement (``core.perception.measurement``)
differs from the geometric mapper, so where the two disagree the pose lies within a
pixel's worth of a class boundary (tests/test_vision.py checks this; ``agreement``
measures how often).

``features`` (hence ``map``) draws ``BATCH_FIELDS`` images at a time and measures
them together with ``measure_rendered``, equal to ``measure`` image by image.

Noise and delay (paper 7b, ``core.perception.noise``) are options: ``VisionMapper(n, params,
noise="paper", delay_frames=2, rng=generator)``.
"""
from __future__ import annotations

import numpy as np

from core.params import Params
from core.perception.mapper import classify, project_features
from core.perception.measurement import (
    BATCH_FIELDS,
    FEATURE_KEYS,
    OUTLINE_KEYS,
    ImageMeasurer,
)
from core.perception.noise import NoiseModel, store_features

BATCH_MIN = 4
"chosen: below this many poses a call measures image by image (the batch's fixed cost is larger)."


class VisionMapper(ImageMeasurer):
    """Maps N fields to states through their rendered camera images.

    Same interface as ``core.perception.mapper.GeometricMapper``: ``reset(world, idx)``,
    ``map(world, idx=None)``, ``map_poses(...)``, ``features(...)``, ``last_features``.
    ``last_images[i]`` (also ``image(i)``) is the image field i was mapped from in the
    last ``map`` call. Images are measured by ``ImageMeasurer`` (``measure``,
    ``measure_rendered``); features carry, besides the classify keys, the detected
    outlines of ``OUTLINE_KEYS`` for ``camera.annotate``.

    ``noise`` (a name of ``core.perception.noise.NOISE_PRESETS`` or a ``NoiseParams``),
    ``delay_frames`` and ``rng`` (a ``numpy.random.Generator``) add the errors of paper 7b.
    """

    name = "vision"

    def __init__(self, n_fields: int, params: Params | None = None, noise=None, delay_frames: int | None = 0,
                 rng: np.random.Generator | None = None):
        super().__init__(params)
        self.n = int(n_fields)
        self.sp = self.params.states
        self.ball_memory = np.ones(self.n, dtype=np.int8)
        self.goal_memory = np.ones(self.n, dtype=np.int8)
        self.last_features: dict[str, np.ndarray] | None = None
        self.last_images = np.zeros((self.n, self.height, self.width, 3), np.uint8)
        self._make_batch()
        self.noise = None
        if noise not in (None, "none") or delay_frames:
            self.noise = NoiseModel(self.n, noise, delay_frames, rng, self.cam)

    def _make_batch(self) -> None:
        self._batch = np.empty((BATCH_FIELDS, self.height, self.width, 3), np.uint8)
        self._derived.add("_batch")  # scratch: rebuilt on unpickling, not saved

    def __setstate__(self, state: dict) -> None:
        super().__setstate__(state)
        self._make_batch()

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

    def measure_one(self, robot_xy, robot_theta, ball_xy, row: int = 0) -> list:
        """``features`` of one pose as the list ``core.perception.scalar.FEATURES`` of Python
        values (the same values: one image is measured by ``measure``), its image drawn
        into ``last_images[row]``; for a single field, where ``features`` costs more in
        its batch bookkeeping than in the image."""
        image = self.last_images[row]
        np.copyto(image, self.camera.background)
        self.camera.draw(image, robot_xy, robot_theta, ball_xy)
        m = self.measure(image)
        return [m[0] != 0.0, float(m[1]), float(m[2]), m[3] != 0.0, float(m[4]), float(m[5]), float(m[6])]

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
