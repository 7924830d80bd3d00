"""The reference loop for students (core/learning/reference.py) is the Trainer with one field:
the same Q-table, bit for bit, and the same LEM shifts. The budgets below see every way an
action ends (state change, goal, out, the attempt cap and the action cap)."""
import numpy as np
import pytest

from core.learning.config import TrainConfig
from core.learning.reference import train
from core.learning.training import Trainer


def both(**kw):
    config = TrainConfig(fields=1, workers=1, **kw)
    ref = train(config)
    trainer = Trainer(config)
    summary = trainer.run()
    return ref, trainer, summary


def assert_same(ref, trainer, summary):
    assert np.array_equal(ref["q"], trainer.q)
    assert [s["step"] for s in ref["shifts"]] == [s["step"] for s in summary["shifts"]]
    assert ref["shifts"] == summary["shifts"]
    assert (ref["primitives"], ref["updates"]) == (trainer.primitives, trainer.updates)
    assert (ref["attempts"], ref["goals"]) == (trainer.attempts, trainer.goals)
    assert ref["stage"] == summary["stage"]


@pytest.mark.parametrize("seed, dt", [(0, 200), (3, 100)])
def test_reference_equals_trainer_with_lem(seed, dt):
    ref, trainer, summary = both(seed=seed, steps=8000, dt=dt, curriculum="lem-goal-size")
    assert ref["shifts"], "the budget should include a LEM shift"
    assert ref["sum_max_q"] > 0
    assert_same(ref, trainer, summary)


def test_reference_equals_trainer_with_a_greedy_behaviour():
    ref, trainer, summary = both(seed=0, steps=8000, dt=100, curriculum="lem-goal-size", explore_epsilon=0.5)
    assert ref["shifts"]
    assert_same(ref, trainer, summary)


def test_reference_equals_trainer_without_curriculum():
    ref, trainer, summary = both(seed=9, steps=6000, dt=200, curriculum="none")
    assert ref["shifts"] == [] and ref["goals"] >= 1 and ref["sum_max_q"] > 0
    assert trainer.timeouts >= 1  # an attempt ended at params.actions.max_primitives_per_attempt
    assert_same(ref, trainer, summary)


def test_reference_runs_one_field_only():
    with pytest.raises(ValueError, match="one field"):
        train(TrainConfig(fields=2, steps=10))
