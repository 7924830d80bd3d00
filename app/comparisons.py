"""A lesson's comparison runs: trainers of their own, trained alongside the learner.

A lesson (app/lessons.py) may name runs to compare with its own (LEM against none,
primitive actions against state-change ones, three discount factors): each is a core
``Trainer`` built from the lesson run's config with the comparison's settings on top,
the same number of fields. The worker steps them in fast mode, one primitive of all
their fields per primitive of the learner's, so every run has had the same budget of
primitive steps at any moment. No threads here: the session's worker owns them.
"""
from __future__ import annotations

from dataclasses import dataclass

from core.learning.training import Trainer
from core.params import Params

from .lessons import Lesson, comparison_config


@dataclass
class ComparisonRun:
    label: str
    note: str
    overrides: dict
    trainer: Trainer

    def settings(self, base: dict) -> dict:
        """The run's dashboard settings for a saved run's record: the lesson run's, with its
        own on top (those that are dashboard settings; ``describe`` names all of them)."""
        return {**base, **{k: v for k, v in self.overrides.items() if k in base}}

    def describe(self) -> str:
        return f"comparison {self.label}: " + ", ".join(f"{k}={v}" for k, v in self.overrides.items())


def build_runs(lesson: Lesson | None, settings, params: Params) -> list[ComparisonRun]:
    """The comparison runs of ``lesson`` for the lesson run's ``settings`` (none without a lesson)."""
    if lesson is None:
        return []
    return [ComparisonRun(c.label, c.note, dict(c.settings), Trainer(comparison_config(settings, c), params))
            for c in lesson.comparisons]
