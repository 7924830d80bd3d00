"""Checkpoints and resume (core/learning/trainer_state.py, core/files/checkpoints.py, lemsoccer train --resume).

* a resumed run ends with the Q-table of an uninterrupted run, bit for bit (1 and 2 workers,
  and with sensor noise and delay, whose generator and delay line are saved too);
* ``lemsoccer train`` killed with SIGKILL at seeded random moments resumes every time,
  loses at most one checkpoint interval, leaves no unreadable file, and ends with the
  uninterrupted run's Q-table;
* truncated, corrupted, foreign or pickled checkpoint files are refused with a reason,
  and the newest whole one is used instead.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from core.files import checkpoints as ckf
from core.files.qtable import load_qtable
from core.learning import sim_state
from core.learning import trainer_state as ck
from core.learning.config import TrainConfig
from core.learning.training import Trainer
from core.params import Params


def _same_run(a: Trainer, b: Trainer) -> None:
    np.testing.assert_array_equal(a.q, b.q)
    sa, sb = a.summary(), b.summary()
    sa.pop("wall_s"), sb.pop("wall_s"), sa.pop("steps_per_s"), sb.pop("steps_per_s")
    assert sa == sb
    assert json.dumps(a.metrics) == json.dumps(b.metrics)


@pytest.mark.parametrize("workers", [1, 2])
def test_resumed_run_equals_uninterrupted(tmp_path, workers):
    config = TrainConfig(steps=200_000, fields=64, dt=500, seed=5, workers=workers, checkpoint_every=50_000)
    whole = Trainer(config)
    whole.run()  # no files: the rebuild at every checkpoint happens all the same
    cut = Trainer(config)
    writer = ckf.CheckpointWriter(str(tmp_path))
    cut.run(steps=120_000, on_checkpoint=writer)  # then "killed": never used again
    steps = [s for s, _ in ckf.list_checkpoints(str(tmp_path))]
    assert len(steps) == 2 and steps[0] >= 100_000 and steps[0] - steps[1] < 50_000 + 64 * config.chunk
    resumed, path, refused = Trainer.resume(str(tmp_path))
    assert resumed.primitives == steps[0] and not refused
    resumed.run()
    _same_run(whole, resumed)
    if workers == 1:  # from the older one as well
        os.unlink(path)
        older, _, _ = Trainer.resume(str(tmp_path))
        assert older.primitives == steps[1]
        older.run()
        _same_run(whole, older)


def test_resume_with_noise_and_delay(tmp_path):
    config = TrainConfig(steps=40_000, fields=32, dt=300, seed=1, noise="paper", delay_frames=2,
                         checkpoint_every=10_000)
    whole = Trainer(config)
    whole.run()
    cut = Trainer(config)
    cut.run(steps=25_000, on_checkpoint=ckf.CheckpointWriter(str(tmp_path)))
    arrays, meta = ckf.read_checkpoint(ckf.list_checkpoints(str(tmp_path))[0][1])
    assert {"sim0.noise_line", "sim0.base_ball_memory"} <= set(arrays) and meta["sims"][0]["noise_rng"]
    resumed, _, _ = Trainer.resume(str(tmp_path))
    resumed.run()
    _same_run(whole, resumed)


@pytest.mark.parametrize("options", [dict(), dict(noise="paper"), dict(delay_frames=2), dict(mapper="vision"),
                                     dict(mapper="vision", noise="paper", delay_frames=1)])
def test_layout_from_config_matches_the_simulation(options):
    t = Trainer(TrainConfig(fields=3, **options))
    assert sim_state.layout_of(t.sim) == sim_state.sim_layout(t.config, 3)
    arrays, meta = t.state_dict()
    t.load_state_dict(*ckf.unpack(ckf.pack(arrays, meta)))  # a whole round trip through the checks
    again, _ = t.state_dict()
    assert set(again) == set(arrays) and all(np.array_equal(again[k], arrays[k]) for k in arrays)


# --------------------------------------------------------------- SIGKILL
EVERY, FIELDS, STEPS = 20_000, 64, 300_000
TRAIN = ["--steps", str(STEPS), "--fields", str(FIELDS), "--dt", "500", "--seed", "2", "--workers", "1",
         "--checkpoint-every", str(EVERY)]


def _lemsoccer(*args):
    return [sys.executable, "-m", "app.cli", "train", *args]


def _progress(path) -> int:
    found = re.findall(r"([\d,]+) steps", open(path, errors="replace").read())
    return int(found[-1].replace(",", "")) if found else 0


def _check_folder(folder, config) -> int:
    """Every checkpoint file reads and validates; returns the newest step."""
    found = ckf.list_checkpoints(folder)
    assert found, "no checkpoint left"
    for _, path in found:
        arrays, meta = ckf.read_checkpoint(path)
        ck.check_trainer_state(config, Params(), arrays, meta)
    for name in os.listdir(folder):
        assert name.startswith(("ckpt-", ".tmp-ckpt-")), name
    return found[0][0]


def test_sigkill_at_random_moments_resumes_every_time(tmp_path):
    ref_out, out = tmp_path / "whole", tmp_path / "killed"
    ref = subprocess.Popen(_lemsoccer(*TRAIN, "--out", str(ref_out), "--quiet"), stdout=subprocess.DEVNULL,
                           stderr=subprocess.PIPE)
    config = TrainConfig(steps=STEPS, fields=FIELDS, dt=500, seed=2, workers=1, checkpoint_every=EVERY)
    folder = str(out / "checkpoints")
    rng = np.random.default_rng(20240)
    kills, lost, mid_write, startup_kills, newest = 0, [], 0, 0, None
    while kills < 12:
        log = tmp_path / f"run{kills}.err"
        cmd = _lemsoccer(*TRAIN, "--out", str(out)) if newest is None else _lemsoccer("--resume", str(out))
        with open(log, "w") as err:
            proc = subprocess.Popen([*cmd, "--progress-every", "0.02"], stdout=subprocess.DEVNULL, stderr=err)
        during_startup = newest is not None and rng.random() < 0.2
        while not during_startup and not _progress(log):  # kill moments count from the start of training
            if proc.poll() is not None:
                break
            time.sleep(0.005)
        try:
            proc.wait(timeout=rng.uniform(0.0, 0.3) if during_startup else rng.uniform(0.0, 0.8))
            assert proc.returncode == 0, open(log).read()  # finished first: resume again from the last one
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            kills += 1
            startup_kills += during_startup
        text = open(log, errors="replace").read()
        if newest is not None:
            m = re.search(r"resuming from \S+ at step ([\d,]+)", text)
            if m:  # (a kill during start-up may come before this line)
                assert int(m.group(1).replace(",", "")) == newest
        mid_write += any(n.startswith(".tmp-ckpt-") for n in os.listdir(folder))
        reached = max(_progress(log), newest or 0)
        newest = _check_folder(folder, config)
        lost.append(reached - newest)
        assert reached - newest < EVERY + FIELDS, (reached, newest)  # at most one interval of steps
    final = subprocess.run(_lemsoccer("--resume", str(out), "--quiet", "--json"), capture_output=True, text=True,
                           timeout=120)
    assert final.returncode == 0, final.stderr
    assert not any(n.startswith(".tmp-ckpt-") for n in os.listdir(folder))  # the writer cleared them
    _, ref_err = ref.communicate(timeout=120)
    assert ref.returncode == 0, ref_err
    np.testing.assert_array_equal(load_qtable(str(out / "qtable.npz")), load_qtable(str(ref_out / "qtable.npz")))
    assert json.loads(final.stdout.strip().splitlines()[-1])["steps"] >= STEPS
    assert sum(x > 0 for x in lost) >= 5  # most kills came while training, after some progress
    print(f"\nsigkill: {kills} kills ({startup_kills} during start-up, {mid_write} while writing a checkpoint); "
          f"steps lost (lower bounds) {lost}")


# --------------------------------------------------------------- bad files
@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    """A run folder with two whole checkpoints, made by the command line."""
    out = tmp_path_factory.mktemp("run")
    r = subprocess.run(_lemsoccer("--steps", "30000", "--fields", "16", "--dt", "300", "--workers", "1",
                                  "--checkpoint-every", "10000", "--out", str(out), "--quiet"),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return out


def _copy(run_folder, tmp_path):
    import shutil

    dst = tmp_path / "run"
    shutil.copytree(run_folder, dst)
    found = ckf.list_checkpoints(str(dst / "checkpoints"))
    assert len(found) == 2
    return dst, found[0][1], found[1][1]


def _rewrite(path, change):
    arrays, meta = ckf.read_checkpoint(path)
    change(arrays, meta)
    with open(path, "wb") as fh:
        fh.write(ckf.npz_bytes(ckf.pack(arrays, meta)))


def _truncate(p):
    data = open(p, "rb").read()
    open(p, "wb").write(data[: len(data) // 2])


def _flip_byte(p):
    data = bytearray(open(p, "rb").read())
    data[len(data) // 3] ^= 0xFF
    open(p, "wb").write(bytes(data))


def _pickled(p):
    arrays, meta = ckf.read_checkpoint(p)
    arrays["q"] = np.array([{"not": "data"}], dtype=object)
    with open(p, "wb") as fh:
        np.savez(fh, **ckf.pack(arrays, meta))  # np.savez pickles object arrays


def _bump_version(a, m):
    m["version"] = 99


def _wrong_shape(a, m):
    a["sim0.state"] = a["sim0.state"][:-1]


def _bad_state(a, m):
    a["sim0.state"][0] = 400


def _bad_rng(a, m):
    m["sims"][0]["rng"]["state"] = "seven"


def _other_config(a, m):
    m["config"]["fields"] = 8


@pytest.mark.parametrize("damage, reason", [
    (_truncate, "not a readable .npz"),
    (_flip_byte, "not a readable .npz"),  # zip CRC
    (lambda p: open(p, "wb").write(b"hello"), "not an .npz"),
    (_pickled, "allow_pickle"),
    (lambda p: _rewrite(p, _bump_version), "version 99"),
    (lambda p: _rewrite(p, _wrong_shape), "array state"),
    (lambda p: _rewrite(p, _bad_state), "values outside"),
    (lambda p: _rewrite(p, _bad_rng), "generator state"),
    (lambda p: _rewrite(p, _other_config), "fields"),
])
def test_damaged_newest_checkpoint_falls_back_to_the_previous(run_folder, tmp_path, damage, reason):
    run, newest, previous = _copy(run_folder, tmp_path)
    damage(newest)
    trainer, path, refused = Trainer.resume(str(run / "checkpoints"))
    assert path == previous and trainer.primitives == int(re.search(r"(\d+)\.npz", previous).group(1))
    assert [p for p, _ in refused] == [newest] and reason in refused[0][1], refused


def test_a_small_file_that_unpacks_huge_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(ckf, "MAX_CHECKPOINT_BYTES", 50_000)
    path = tmp_path / "ckpt-000000000000001.npz"
    np.savez_compressed(path, q=np.zeros(100_000, dtype=np.uint8), state_json=np.zeros(1, dtype=np.uint8))
    assert path.stat().st_size < 50_000
    with pytest.raises(ValueError, match="unpack to more than"):
        ckf.read_checkpoint(str(path))


WRITE_FOREVER = """
import sys
from core.learning import sim_state
from core.learning import trainer_state as ck
from core.files import checkpoints as ckf
arrays, meta = ckf.read_checkpoint(sys.argv[1])
members = ckf.pack(arrays, meta)
writer = ckf.CheckpointWriter(sys.argv[2])
step = int(sys.argv[3])
print("writing", flush=True)
while True:
    step += 1
    writer(step, members)
"""


def test_sigkill_while_writing_leaves_only_whole_files(run_folder, tmp_path):
    """A process that does nothing but write checkpoints, killed at random moments: most
    kills land in a write, and every ckpt-*.npz left is whole."""
    _, source = ckf.list_checkpoints(str(run_folder / "checkpoints"))[0]
    folder = tmp_path / "ckpts"
    config = TrainConfig.from_state(ckf.read_checkpoint(source)[1])
    rng = np.random.default_rng(7)
    step, temps_seen, kills = 0, 0, 0
    while kills < 10 or (step <= 10 and kills < 80):  # on a busy machine fewer writes end per kill
        kills += 1
        proc = subprocess.Popen([sys.executable, "-c", WRITE_FOREVER, source, str(folder), str(step)],
                                stdout=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == "writing"
        time.sleep(rng.uniform(0.01, 0.2))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        proc.stdout.close()
        temps_seen += any(n.startswith(".tmp-ckpt-") for n in os.listdir(folder))
        step = _check_folder(str(folder), config)
        assert len(ckf.list_checkpoints(str(folder))) <= 3  # keep=2, plus one renamed before the old one went
    print(f"\nkilled while writing: temp files left by {temps_seen} of {kills} kills; all checkpoints whole")
    assert step > 10  # the writes went on across the kills


def test_command_line_skips_a_damaged_checkpoint_and_sets_it_aside(run_folder, tmp_path):
    run, newest, previous = _copy(run_folder, tmp_path)
    _truncate(newest)
    open(os.path.join(run, "checkpoints", ".tmp-ckpt-left-by-a-kill"), "wb").write(b"PK\x03\x04 half")
    r = subprocess.run(_lemsoccer("--resume", str(run), "--quiet"), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "skipped" in r.stderr and "not a readable .npz" in r.stderr and "resuming from" in r.stderr
    assert os.path.exists(newest + ".refused")
    names = os.listdir(run / "checkpoints")
    assert not any(n.startswith(".tmp-") for n in names)
    for _, path in ckf.list_checkpoints(str(run / "checkpoints")):
        ckf.read_checkpoint(path)


def test_no_usable_checkpoint_is_a_clear_error(run_folder, tmp_path):
    run, newest, previous = _copy(run_folder, tmp_path)
    _truncate(newest)
    _flip_byte(previous)
    with pytest.raises(ValueError, match="no usable checkpoint.*not a readable"):
        Trainer.resume(str(run / "checkpoints"))
    r = subprocess.run(_lemsoccer("--resume", str(run), "--quiet"), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "no usable checkpoint" in r.stderr
    r = subprocess.run(_lemsoccer("--resume", str(tmp_path / "nothing")), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "no folder" in r.stderr
    os.makedirs(tmp_path / "empty")
    r = subprocess.run(_lemsoccer("--resume", str(tmp_path / "empty")), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "no checkpoint" in r.stderr


def test_resume_refuses_flags_that_change_the_run(run_folder, tmp_path):
    run, _, _ = _copy(run_folder, tmp_path)
    r = subprocess.run(_lemsoccer("--resume", str(run), "--fields", "32", "--checkpoint-every", "5000"),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--fields 32 (checkpoint: 16)" in r.stderr and "--checkpoint-every" in r.stderr


def test_other_params_are_refused(run_folder, tmp_path):
    from dataclasses import replace

    run, _, _ = _copy(run_folder, tmp_path)
    params = Params(learning=replace(Params().learning, reward_goal=2.0))
    with pytest.raises(ValueError, match="Params"):
        Trainer.resume(str(run / "checkpoints"), params=params)


def test_files_hold_no_pickle_and_a_versioned_header(run_folder):
    import zipfile

    for _, path in ckf.list_checkpoints(str(run_folder / "checkpoints")):
        with np.load(path, allow_pickle=False) as z:
            members = {k: z[k] for k in z.files}
        assert all(a.dtype != object for a in members.values())
        meta = json.loads(members["state_json"].tobytes())
        assert meta["format"] == ckf.FORMAT and meta["version"] == ckf.VERSION
        assert meta["config"]["checkpoint_every"] == 10_000
        assert zipfile.is_zipfile(path)


def test_fresh_run_never_mixes_with_an_earlier_runs_checkpoints(run_folder, tmp_path):
    run, _, _ = _copy(run_folder, tmp_path)
    steps = [s for s, _ in ckf.list_checkpoints(str(run / "checkpoints"))]
    fresh = _lemsoccer("--steps", "5000", "--fields", "16", "--workers", "1", "--checkpoint-every", "100000",
                       "--out", str(run), "--quiet")
    r = subprocess.run(fresh, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "already holds a run" in r.stderr, r.stderr  # refused: tests/test_files.py
    assert [s for s, _ in ckf.list_checkpoints(str(run / "checkpoints"))] == steps
    r = subprocess.run([*fresh, "--overwrite"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "aside to" in r.stderr, r.stderr
    assert [s for s, _ in ckf.list_checkpoints(str(run / "checkpoints"))] == [0]
    (aside,) = tmp_path.glob("run.previous-*")
    assert [s for s, _ in ckf.list_checkpoints(str(aside / "checkpoints"))] == steps  # kept, not deleted
