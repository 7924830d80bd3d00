"""The one mapper factory: a mapper by name, with sensor noise and delay (paper 7b) when asked.

Every caller (training fields, evaluation, the environment, traces, the dashboard) builds
its mapper here, so "which mapper, wrapped how, drawing from which generator" is decided
once.
"""
from __future__ import annotations

import numpy as np

from core.params import Params
from core.perception.mapper import GeometricMapper
from core.perception.noise import NoisyMapper
from core.perception.vision import VisionMapper

MAPPERS = ("geometric", "vision")
NOISES = ("none", "paper")  # the presets a run picks by name (NOISE_PRESETS also holds paper+delay)


def is_noisy(noise, delay_frames: int = 0) -> bool:
    """Whether a mapper with these settings carries a noise model (noise or delay)."""
    return noise not in (None, "none") or bool(delay_frames)


def mapper_class_name(name: str, noise="none", delay_frames: int = 0) -> str:
    """The class ``make_mapper`` builds for these settings (checkpoints check it)."""
    if name == "vision":
        return "VisionMapper"
    return "NoisyMapper" if is_noisy(noise, delay_frames) else "GeometricMapper"


def make_mapper(name: str, n_fields: int, params: Params | None = None, noise="none", delay_frames: int | None = 0,
                rng: np.random.Generator | None = None):
    """Mapper by name for ``n_fields`` fields: "geometric" (exact projection) or "vision"
    (OpenCV image, core.perception.vision). With noise or delay, its noise model draws
    from ``rng`` (seed 0 when none is given: a run stays reproducible)."""
    params = params or Params()
    noisy = is_noisy(noise, delay_frames)
    opts = {"noise": noise, "delay_frames": delay_frames,
            "rng": rng if rng is not None else np.random.default_rng(0)} if noisy else {}
    if name == "geometric":
        base = GeometricMapper(n_fields, params.field, params.camera, params.states)
        return NoisyMapper(base, **opts) if noisy else base
    if name == "vision":
        return VisionMapper(n_fields, params, **opts)
    raise ValueError(f"unknown mapper {name!r}; choose one of {', '.join(MAPPERS)}")
