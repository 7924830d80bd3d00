"""Tests for core/experiments/sweep/run.py, core/experiments/sweep/engines.py and `lemsoccer sweep`: tiny budgets throughout."""
import csv
import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from core.experiments import gridworld as gw
from core.experiments.sweep.run import run_sweep, tasks_csv
from core.experiments.sweep.stats import mean_ci, t_quantile
from core.experiments.sweep.store import TaskStore
from core.experiments.sweep.tasks import parse_param, parse_seeds, run_task, tasks_for

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# columns that say where and when a task ran, not what it computed
VOLATILE = {"wall_s", "finished_utc", "host", "engine"}


def read_rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def results_by_task(path):
    return {r["task_id"]: {k: v for k, v in r.items() if k not in VOLATILE} for r in read_rows(path)}


# ------------------------------------------------------------------ statistics
@pytest.mark.parametrize("df, expected", [(1, 12.706204736), (4, 2.776445105), (9, 2.262157163),
                                          (29, 2.045229642), (1000, 1.962339081)])
def test_t_quantile_matches_tables(df, expected):
    assert t_quantile(0.975, df) == pytest.approx(expected, abs=1e-7)


def test_mean_ci_is_t_based_and_skips_nan():
    x = [1.0, 2.0, 3.0, 4.0, float("nan")]
    ci = mean_ci(x)
    half = t_quantile(0.975, 3) * np.std([1, 2, 3, 4], ddof=1) / 2.0
    assert ci["n"] == 4 and ci["mean"] == 2.5 and ci["median"] == 2.5
    assert ci["ci95_low"] == pytest.approx(2.5 - half) and ci["ci95_high"] == pytest.approx(2.5 + half)
    one = mean_ci([7.0])
    assert one["mean"] == 7.0 and math.isnan(one["ci95_low"])
    assert mean_ci([])["n"] == 0


# ------------------------------------------------------------------ tasks
def test_parse_seeds_and_params():
    assert parse_seeds("0..4") == [0, 1, 2, 3, 4]
    assert parse_seeds("0..2,7,1") == [0, 1, 2, 7]
    assert parse_param("alpha=0.1, 0.25") == ("alpha", ["0.1", "0.25"])
    for bad in ("3..1", "a", ""):
        with pytest.raises(ValueError):
            parse_seeds(bad)
    with pytest.raises(ValueError):
        parse_param("alpha")


def test_grid_is_product_typed_by_defaults_and_ids_stable():
    tasks = tasks_for("fig6", [0, 1], {"alpha": ["0.1", "0.25"], "n_max": ["4.0"]})
    assert len(tasks) == 4
    assert {t.config["alpha"] for t in tasks} == {0.1, 0.25}
    assert all(t.config["n_max"] == 4 and isinstance(t.config["n_max"], int) for t in tasks)
    again = tasks_for("fig6", [0, 1], {"alpha": ["0.10", "0.25"], "n_max": ["4"]})
    assert [t.task_id for t in tasks] == [t.task_id for t in again]
    assert len({t.task_id for t in tasks}) == 4
    with pytest.raises(ValueError, match="no parameter"):
        tasks_for("fig6", [0], {"bogus": ["1"]})
    with pytest.raises(ValueError, match="unknown experiment"):
        tasks_for("fig99", [0])


def test_fig6_seeds_are_the_runs_of_the_single_command():
    ref = gw.run_fig6(ns=(2, 3, 4, 5), seeds=3, seed=0)
    rows = [run_task(t) for t in tasks_for("fig6", [0, 1, 2], {"n_max": ["5"]})]
    assert all(r["status"] == "ok" for r in rows)
    for method in gw.METHODS:
        medians = [float(np.median([r[f"{method}_steps_k{k}"] for r in rows])) for k in ref["k"]]
        assert medians == ref[method]


def test_fig8_task_trains_the_runs_of_run_figure():
    from core.experiments.figures import run_figure

    ref = run_figure("fig8", steps=3000, seed=1, fields=16)
    task = tasks_for("fig8", [1], {"steps": ["3000"], "fields": ["16"], "curve_points": ["3"]})[0]
    row = run_task(task)
    assert row["status"] == "ok", row["error"]
    for name, r in ref.items():
        for key in ("updates", "attempts", "goals", "stage"):
            assert row[f"{name}/{key}"] == r["summary"][key]
        curve = [row[f"{name}/curve_{i:02d}"] for i in (1, 2, 3)]
        assert curve == sorted(curve) and row[f"{name}/sum_max_q"] == curve[-1]  # Q only grows from zero here
    assert math.isnan(row["lem/shift1_step"]) and "no-lem/shift1_step" not in row


def test_eval_adapter_smoke():
    pytest.importorskip("core.experiments.table2")
    task = tasks_for("table2", [0], {"steps": ["2000"], "fields": ["16"], "episodes": ["8"]})[0]
    row = run_task(task)
    assert row["status"] == "ok", row["error"]
    assert row["servo2/episodes"] == 8 and 0.0 <= row["learned/success"] <= 1.0
    assert row["servo2/paper_success"] == pytest.approx(0.986)


# ------------------------------------------------------------------ the store
def test_store_appends_grows_header_and_drops_a_torn_line(tmp_path):
    path = str(tmp_path / "t.csv")
    store = TaskStore(path)
    store.append({"task_id": "a", "experiment": "x", "seed": 0, "status": "error", "error": "boom\nline 2",
                  "config": "{}"})
    store.append({"task_id": "b", "experiment": "x", "seed": 1, "status": "ok", "error": "", "config": "{}",
                  "value": 0.1})
    store.append({"task_id": "a", "experiment": "x", "seed": 0, "status": "ok", "error": "", "config": "{}",
                  "value": 1 / 3})
    with open(path, "a") as fh:
        fh.write("c,x,2,ok,,0.1")  # a row cut short by a kill
    again = TaskStore(path)
    assert again.done() == {"a", "b"}
    assert float(again.latest()["a"]["value"]) == 1 / 3  # repr round-trips
    assert again.rows[0]["error"] == "boom | line 2"
    with open(path) as fh:
        assert fh.read().endswith("\n")


# ------------------------------------------------------------------ sweeps
def test_failing_task_is_reported_and_others_finish(tmp_path):
    grid = {"max_steps": ["0", "200000"], "n_max": ["3"]}
    logs = []
    rep = run_sweep("fig6", [0, 1, 2], grid, out=str(tmp_path), workers=2, plots=False, log=logs.append)
    assert rep.tasks == 6 and rep.ran == 6 and len(rep.failed) == 3 and len(logs) == 3
    assert all("max_steps must be >= 1" in r["error"] for r in rep.failed)
    ok = [r for r in read_rows(rep.csv_path) if r["status"] == "ok"]
    assert len(ok) == 3 and {r["param_max_steps"] for r in ok} == {"200000"}
    again = run_sweep("fig6", [0, 1, 2], grid, out=str(tmp_path), workers=2, plots=False)
    assert again.skipped == 3 and again.ran == 3 and len(again.failed) == 3  # failed tasks are retried


def test_cli_writes_csv_aggregate_and_plot(tmp_path, capsys):
    from app.cli import main

    out = str(tmp_path)
    code = main(["sweep", "fig6", "--seeds", "0..3", "--param", "n_max=4", "--param", "alpha=0.25,0.5",
                 "--workers", "2", "--out", out, "--quiet", "--json"])
    assert code == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["tasks"] == 8 and report["failed"] == 0
    rows = read_rows(os.path.join(out, "fig6_tasks.csv"))
    assert len(rows) == 8
    r = rows[0]
    assert r["package_version"] and r["engine"] == "local" and float(r["wall_s"]) > 0
    assert json.loads(r["config"])["n_max"] == 4
    agg = [a for a in read_rows(os.path.join(out, "fig6_aggregate.csv")) if a["metric"] == "lem_steps_k6"]
    assert len(agg) == 2 and all(a["n"] == "4" for a in agg)
    assert all(float(a["ci95_low"]) <= float(a["mean"]) <= float(a["ci95_high"]) for a in agg)
    assert os.path.getsize(os.path.join(out, "fig6_ci.png")) > 10_000
    code = main(["sweep", "fig6", "--seeds", "0..3", "--param", "n_max=4", "--param", "alpha=0.25,0.5",
                 "--workers", "2", "--out", out, "--quiet", "--json"])
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 0 and report["skipped"] == 8 and report["ran"] == 0


@pytest.fixture
def local_ray():
    ray = pytest.importorskip("ray", reason="ray is not installed: pip install 'ray>=2.9,<3'")
    ray.init(num_cpus=2, include_dashboard=False)
    yield ray
    ray.shutdown()


def test_local_and_ray_engines_give_identical_results(tmp_path, local_ray):
    for experiment, grid, seeds in (("fig6", {"n_max": ["5"], "alpha": ["0.25", "0.5"]}, [0, 1, 2, 3]),
                                    ("fig8", {"steps": ["3000"], "fields": ["16"], "curve_points": ["2"]}, [0, 1])):
        local = run_sweep(experiment, seeds, grid, out=str(tmp_path / "local"), engine="local", workers=2,
                             plots=False)
        on_ray = run_sweep(experiment, seeds, grid, out=str(tmp_path / "ray"), engine="ray", plots=False)
        assert not local.failed and not on_ray.failed
        a, b = results_by_task(local.csv_path), results_by_task(on_ray.csv_path)
        assert len(a) == len(seeds) * (2 if experiment == "fig6" else 1)
        assert a == b
    assert {r["engine"] for r in read_rows(on_ray.csv_path)} == {"ray"}


def test_killed_sweep_reruns_only_the_missing_tasks(tmp_path):
    out = str(tmp_path)
    seeds, grid = "0..11", {"n_max": ["8"]}
    cmd = [sys.executable, "-m", "app.cli", "sweep", "fig6", "--seeds", seeds, "--param", "n_max=8",
           "--workers", "1", "--out", out, "--quiet", "--no-plot"]
    proc = subprocess.Popen(cmd, cwd=ROOT, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    path = tasks_csv(out, "fig6")
    deadline = time.time() + 60
    try:
        while time.time() < deadline:
            if os.path.exists(path) and len(TaskStore(path).done()) >= 3:
                break
            assert proc.poll() is None, "the sweep ended before it could be killed"
            time.sleep(0.02)
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its pool worker, mid-task
    finally:
        proc.wait(timeout=30)
    before = TaskStore(path).done()
    all_ids = {t.task_id for t in tasks_for("fig6", parse_seeds(seeds), grid)}
    assert 3 <= len(before) < len(all_ids)
    with open(path, "a") as fh:
        fh.write("deadbeef,fig6,3")  # as if the kill had cut a row in half
    rep = run_sweep("fig6", parse_seeds(seeds), grid, out=out, workers=1, plots=False)
    assert rep.skipped == len(before) and rep.ran == len(all_ids) - len(before) and not rep.failed
    rows = read_rows(path)
    assert sorted(r["task_id"] for r in rows) == sorted(all_ids)  # every task exactly once
    ran_now = {r["task_id"] for r in rows[len(before):]}
    assert ran_now == all_ids - before


def test_a_killed_pool_worker_costs_no_task(tmp_path):
    import multiprocessing as mp
    import threading

    out, grid, seeds = str(tmp_path), {"n_max": ["8"]}, list(range(8))
    done = {}

    def sweep():
        try:
            done["rep"] = run_sweep("fig6", seeds, grid, out=out, workers=2, plots=False)
        except BaseException as exc:  # shown by the assertion below, not lost in a thread
            done["error"] = exc

    thread = threading.Thread(target=sweep)
    thread.start()
    path = tasks_csv(out, "fig6")
    deadline = time.time() + 60
    while time.time() < deadline and not (os.path.exists(path) and TaskStore(path).done()):
        time.sleep(0.02)
    workers = [p for p in mp.active_children() if p.is_alive()]
    assert workers, "no pool worker to kill"
    os.kill(workers[0].pid, signal.SIGKILL)
    thread.join(timeout=120)
    assert "rep" in done, f"the sweep did not finish: {done.get('error')!r}"
    rep = done["rep"]
    assert not rep.failed and rep.ran == len(seeds)  # the tasks in flight ran again in a fresh pool
    assert len(TaskStore(path).done()) == len(seeds)


class _BrokenOnFirstSubmit:
    """A stand-in pool: the first pool's first submit finds it broken (a worker died between
    two results, before any future said so); the others run tasks at once, in this process."""

    made = 0

    def __init__(self, *args, **kwargs):
        type(self).made += 1
        self.first = type(self).made == 1

    def submit(self, fn, *args):
        from concurrent.futures import Future
        from concurrent.futures.process import BrokenProcessPool

        if self.first:
            raise BrokenProcessPool("a child process terminated abruptly")
        fut = Future()
        fut.set_result(fn(*args))
        return fut

    def shutdown(self, wait=True, cancel_futures=False):
        pass


def test_a_pool_found_broken_at_submit_is_replaced(monkeypatch, tmp_path):
    from core.experiments.sweep import engines

    _BrokenOnFirstSubmit.made = 0
    monkeypatch.setattr(engines, "ProcessPoolExecutor", _BrokenOnFirstSubmit)
    tasks = tasks_for("fig6", [0, 1, 2], {"n_max": ["6"]})
    rows = []
    engines.run_local(tasks, lambda task, row: rows.append(row), workers=2)
    assert _BrokenOnFirstSubmit.made == 2  # one fresh pool, and no task lost or doubled
    assert sorted(r["task_id"] for r in rows) == sorted(t.task_id for t in tasks)
    assert all(r["status"] == "ok" for r in rows)
