import json
import subprocess
import sys

import numpy as np
import pytest

from core.learning.config import TrainConfig
from core.learning.training import Trainer


def test_same_seed_same_qtable():
    a = Trainer(TrainConfig(steps=60_000, fields=64, dt=500, seed=3))
    b = Trainer(TrainConfig(steps=60_000, fields=64, dt=500, seed=3))
    a.run()
    b.run()
    np.testing.assert_array_equal(a.q, b.q)
    c = Trainer(TrainConfig(steps=60_000, fields=64, dt=500, seed=4))
    c.run()
    assert not np.array_equal(a.q, c.q)


def test_lem_training_learns_and_shifts():
    t = Trainer(TrainConfig(steps=600_000, fields=256, dt=1000, alpha=0.25, seed=0))
    s = t.run()
    assert s["goals"] > 0
    assert s["stage"] >= 2 and s["shifts"]
    assert t.q.max() > 0.5  # shooting from a near goal is learned
    assert t.metrics and {"delta_q", "epsilon", "sum_max_q", "stage"} <= set(t.metrics[0])


def test_bad_config_is_refused():
    for bad in (dict(alpha=0.0), dict(gamma=1.0), dict(curriculum="nope"), dict(dt=0), dict(mapper="x"),
                dict(stop_after=4)):
        with pytest.raises(ValueError):
            TrainConfig(**bad).validate()


def test_train_command_writes_its_files(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "app.cli", "train", "--steps", "50000", "--fields", "64", "--dt", "500",
                        "--out", str(out), "--json", "--quiet"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert {"steps", "wall_s", "steps_per_s", "stage", "shifts"} <= set(summary)
    assert summary["steps"] >= 50000
    with np.load(out / "qtable.npz", allow_pickle=False) as z:
        assert z["q"].shape == (319, 9)
        assert z["labels"].shape == (319,)
    for name in ("qtable.csv", "metrics.csv", "config.json"):
        assert (out / name).exists()
    assert len((out / "qtable.csv").read_text().splitlines()) == 320


def test_train_command_rejects_bad_flags(tmp_path):
    r = subprocess.run([sys.executable, "-m", "app.cli", "train", "--alpha", "2", "--out", str(tmp_path / "x")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "alpha" in r.stderr
    assert not (tmp_path / "x").exists()


def test_fig8_experiment_writes_curves_for_every_run(tmp_path):
    import csv

    r = subprocess.run([sys.executable, "-m", "app.cli", "experiment", "fig8", "--steps", "40000", "--workers", "1",
                        "--out", str(tmp_path), "--quiet", "--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(open(tmp_path / "fig8.csv")))
    assert {row["run"] for row in rows} == {"lem", "no-lem", "lem-S1-only", "lem-S1+S2"}
    assert (tmp_path / "fig8.png").stat().st_size > 1000
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["lem"]["steps"] >= 40000


@pytest.mark.parametrize("workers", [1, 2])
def test_a_sets_first_window_holds_only_attempts_started_from_it(monkeypatch, workers):
    """Eqns 4-8 under batching: at a shift every field restarts from S_k at once (every
    worker too), and S_k's first check comes dt updates after that, so S_k is judged on
    experience from S_k only."""
    from core.learning import fieldsim, lem

    started = {}  # id(sim) -> stage key of each field's current attempt

    real_place = fieldsim.FieldSim.place_starts

    def place(self, idx, key, start_mask):
        started.setdefault(id(self), np.zeros(self.n, dtype=int))[idx] = key
        return real_place(self, idx, key, start_mask)

    checks = []
    real_check = lem.Curriculum.check

    def check(self, q, step, updates):
        if workers == 1:  # the fields live in this process: look at every field's attempt
            checks.append((self.stage, started[next(iter(started))].copy(), updates))
        return real_check(self, q, step, updates)

    from core.learning import parallel

    restarts = []
    real_restart = parallel.WorkerPool.restart

    def restart(self, stage, q, eps):
        restarts.append(stage)
        return real_restart(self, stage, q, eps)

    monkeypatch.setattr(fieldsim.FieldSim, "place_starts", place)
    monkeypatch.setattr(lem.Curriculum, "check", check)
    monkeypatch.setattr(parallel.WorkerPool, "restart", restart)
    t = Trainer(TrainConfig(steps=300_000, fields=96, dt=300, alpha=0.25, seed=1, workers=workers, chunk=8))
    t.run()
    shifts = t.curriculum.shifts
    assert len(shifts) >= 1
    if workers == 2:  # every worker was told at once, once per shift
        assert restarts == [sh["to_stage"] for sh in shifts]
    if workers == 1:
        for stage, keys, _ in checks:
            if stage > 1:
                assert (keys == stage).all()  # every field's attempt began from S_stage
    # no check of S_k falls within dt updates of the shift into it
    recs = [m for m in t.metrics]
    for sh in shifts:
        later = [m for m in recs if m["updates"] > sh["updates"]]
        if later:
            assert later[0]["updates"] - sh["updates"] >= t.config.dt
            assert later[0]["stage"] == sh["to_stage"]
