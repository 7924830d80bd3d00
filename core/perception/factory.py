"""The one mapper factory: a mapper by name, with sensor noise and delay (paper 7b) when asked.

Every caller (training fields, evaluation, the environment, traces, the dashboard) builds
its mapper here, so "which mapper, wrapped how, drawing from which generator" is decided
once.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from core.params import Params
from core.perception.mapper import GeometricMapper
from core.perception.noise import NOISE_PRESETS, NoiseParams, NoisyMapper
from core.perception.scalar import FieldMapper
from core.perception.vision import VisionMapper
from core.sim.robot import RobotModel

MAPPERS = ("geometric", "vision")
NOISES = ("none", "paper")  # the presets a run picks by name (NOISE_PRESETS also holds paper+delay)


def is_noisy(noise, delay_frames: int = 0) -> bool:
    """Whether a mapper with these settings carries a noise model (noise or delay)."""
    return noise not in (None, "none") or bool(delay_frames)


def persistent_noise(persist: float) -> NoiseParams:
    """The paper's noise with transmitter errors that last: a garbage frame is followed by
    another with probability ``persist``, and the onset is lowered so that the share of
    garbage frames stays the preset's (stationary share p / (p + 1 - persist))."""
    base = NOISE_PRESETS["paper"]
    onset = base.transmitter * (1.0 - persist) / (1.0 - base.transmitter)
    return replace(base, transmitter=onset, transmitter_persist=persist)


def with_robot(name: str, noise="none", delay_frames: int | None = 0, robot: RobotModel | None = None):
    """(mapper name, noise, delay) once a robot preset's perception effects are added: the
    camera image, the paper's noise with persistent transmitter errors, its delay."""
    if robot is None:
        return name, noise, delay_frames
    if robot.image:
        name = "vision"
    if robot.noise:
        noise = persistent_noise(robot.transmitter_persist)
    if robot.delay_frames:
        delay_frames = max(int(delay_frames or 0), robot.delay_frames)
    return name, noise, delay_frames


def mapper_class_name(name: str, noise="none", delay_frames: int = 0, robot: RobotModel | None = None) -> str:
    """The class ``make_mapper`` builds for these settings (checkpoints check it)."""
    name, noise, delay_frames = with_robot(name, noise, delay_frames, robot)
    if name == "vision":
        return "VisionMapper"
    return "NoisyMapper" if is_noisy(noise, delay_frames) else "GeometricMapper"


def make_mapper(name: str, n_fields: int, params: Params | None = None, noise="none", delay_frames: int | None = 0,
                rng: np.random.Generator | None = None, robot: RobotModel | None = None):
    """Mapper by name for ``n_fields`` fields: "geometric" (exact projection) or "vision"
    (OpenCV image, core.perception.vision). With noise or delay, its noise model draws
    from ``rng`` (seed 0 when none is given: a run stays reproducible). ``robot``: a
    preset's perception effects (core.sim.robot) on top of these settings."""
    params = params or Params()
    name, noise, delay_frames = with_robot(name, noise, delay_frames, robot)
    if name not in MAPPERS:
        raise ValueError(f"unknown mapper {name!r}; choose one of {', '.join(MAPPERS)}")
    noisy = is_noisy(noise, delay_frames)
    opts = {"noise": noise, "delay_frames": delay_frames,
            "rng": rng if rng is not None else np.random.default_rng(0)} if noisy else {}
    if name == "geometric":
        base = GeometricMapper(n_fields, params.field, params.camera, params.states)
        return NoisyMapper(base, **opts) if noisy else base
    return VisionMapper(n_fields, params, **opts)


def make_field_mapper(name: str, params: Params | None = None, noise="none", delay_frames: int | None = 0,
                      rng: np.random.Generator | None = None, robot: RobotModel | None = None) -> FieldMapper:
    """``make_mapper`` for a single field, in scalar Python (core.perception.scalar.FieldMapper):
    the mapper ``make_mapper`` builds for one field decides the measurement (the exact
    projection, or the vision mapper's ``measure_one``) and lends its noise model (drawing
    from ``rng``); ``source`` is that mapper."""
    params = params or Params()
    source = make_mapper(name, 1, params, noise, delay_frames, rng, robot)
    measure = source.measure_one if isinstance(source, VisionMapper) else None
    mapper = FieldMapper(params.field, params.camera, params.states, getattr(source, "noise", None), measure,
                         source.name)
    mapper.source = source
    return mapper
