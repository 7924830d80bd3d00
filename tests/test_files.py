"""Files that never lose a run, one Q-table loader, and the package as pip installs it.

* ``lemsoccer train --out D`` into a D that holds a run refuses in one line (exit 2) and
  changes nothing; ``--overwrite`` moves the old run aside, ``--resume D`` continues it;
* ``--qtable`` (evaluate, experiment) takes a run folder, an .npz, a .csv or a .json, through
  core/files/qtable.py's loader (the dashboard's upload uses it too), and refuses a bad one in
  one line naming the file, with no traceback;
* the wheel holds the dashboard as app/static/ (nothing at a top-level static/), and an
  install of it (not editable) finds and serves its page.
"""
from __future__ import annotations

import io
import json
import os
import pickle
import re
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest

import core.files.qtable as qfile
from app.cli import main
from core.files.checkpoints import list_checkpoints
from core.files.qtable import load_qtable_any, parse_qtable_bytes, qtable_csv, qtable_json, save_qtable
from core.spaces import states as S

ROOT = Path(__file__).resolve().parents[1]
SHAPE = (S.N_STATES, 9)
TABLE = np.random.default_rng(11).normal(size=SHAPE)
SMALL = ["--steps", "3000", "--fields", "16", "--dt", "300", "--workers", "1", "--quiet"]


def lemsoccer(*args, cwd=None, timeout=120):
    env = {k: v for k, v in os.environ.items() if k != "LEMSOCCER_STATIC_DIR"}
    env["PYTHONPATH"] = str(ROOT)
    return subprocess.run([sys.executable, "-m", "app.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd, env=env)


def snapshot(folder: Path) -> dict:
    """Every file and folder under ``folder``: bytes and mtime (ns) of files, mtime of folders."""
    out = {}
    for p in sorted(folder.rglob("*")):
        st = p.lstat()
        out[str(p.relative_to(folder))] = (p.read_bytes() if p.is_file() else None, st.st_mtime_ns)
    return out


def assert_one_line_refusal(r, command: str, *words: str) -> str:
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith(f"lemsoccer {command}: error: "), lines[0]
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


# --------------------------------------------------------------- train never overwrites a run


def fake_run(folder: Path, parts=("qtable.npz", "qtable.csv", "metrics.csv", "config.json", "checkpoints")) -> None:
    """A run folder as train leaves it (the refusal comes before anything is read)."""
    folder.mkdir(parents=True, exist_ok=True)
    for name in parts:
        if name == "qtable.npz":
            save_qtable(str(folder / name), TABLE)
        elif name == "checkpoints":
            (folder / name).mkdir()
            (folder / name / "ckpt-000000000010000.npz").write_bytes(b"a checkpoint")
        else:
            (folder / name).write_text(f"{name} of an earlier run\n")


def test_train_into_a_run_refuses_and_changes_nothing(tmp_path):
    run = tmp_path / "run"
    fake_run(run)
    (run / "notes.txt").write_text("mine")
    before = snapshot(tmp_path)
    r = lemsoccer("train", *SMALL, "--out", run)
    line = assert_one_line_refusal(r, "train", str(run), "already holds a run",
                                   "qtable.npz, qtable.csv, metrics.csv, config.json, checkpoints/", "--overwrite")
    assert "--resume" in line  # it has checkpoints: resuming is offered
    assert snapshot(tmp_path) == before  # bytes and mtimes, and no new file or folder beside it
    assert r.stdout == ""


@pytest.mark.parametrize("part", ["qtable.npz", "qtable.csv", "metrics.csv", "config.json", "checkpoints"])
def test_any_one_file_of_a_run_is_enough_to_refuse(tmp_path, capsys, part):
    run = tmp_path / "run"
    fake_run(run, [part])
    before = snapshot(tmp_path)
    assert main(["train", *SMALL, "--out", str(run)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "already holds a run" in err[0] and part in err[0], err
    assert ("--resume" in err[0]) == (part == "checkpoints")
    assert snapshot(tmp_path) == before


def test_overwrite_moves_the_old_run_aside(tmp_path):
    run = tmp_path / "run"
    fake_run(run)
    (run / "notes.txt").write_text("mine")
    before = snapshot(run)
    r = lemsoccer("train", *SMALL, "--checkpoint-every", "1000", "--out", run, "--overwrite")
    assert r.returncode == 0, r.stderr
    notes = [line for line in r.stderr.splitlines() if "aside" in line]
    assert len(notes) == 1, r.stderr
    m = re.search(r"aside to (\S+)$", notes[0])
    aside = Path(m.group(1))
    assert aside.parent == tmp_path and re.fullmatch(r"run\.previous-\d{8}T\d{6}Z", aside.name), aside
    assert str(run) in notes[0]
    # the old run, byte for byte, is in the aside folder; what was not the run's stays where it was
    moved = snapshot(aside)
    assert {k: v[0] for k, v in moved.items()} == {k: v[0] for k, v in before.items() if k != "notes.txt"}
    assert (run / "notes.txt").read_text() == "mine"
    # and the new run is whole
    assert load_qtable_any(str(run)).shape == SHAPE
    assert list_checkpoints(str(run / "checkpoints"))  # its own checkpoints, none of the old run's
    assert all(p.read_bytes() != b"a checkpoint" for p in (run / "checkpoints").iterdir())
    # a second --overwrite keeps both earlier runs
    r = lemsoccer("train", *SMALL, "--checkpoint-every", "0", "--out", run, "--overwrite")
    assert r.returncode == 0, r.stderr
    assert len(list(tmp_path.glob("run.previous-*"))) == 2


def test_resume_continues_the_run_in_its_folder_and_overwrite_with_it_is_refused(tmp_path):
    run = tmp_path / "run"
    r = lemsoccer("train", *SMALL, "--checkpoint-every", "1000", "--out", run)
    assert r.returncode == 0, r.stderr
    before = snapshot(tmp_path)
    r = lemsoccer("train", "--resume", run, "--overwrite", "--quiet")
    assert_one_line_refusal(r, "train", "--overwrite", "--resume")
    assert snapshot(tmp_path) == before
    r = lemsoccer("train", "--resume", run, "--steps", "5000", "--quiet")
    assert r.returncode == 0 and "resuming from" in r.stderr, r.stderr
    assert not list(tmp_path.glob("run.previous-*"))


def test_a_folder_with_no_whole_checkpoint_is_no_run(tmp_path, capsys):
    """What a kill before the first checkpoint leaves (an empty checkpoints/, a temp file) is trained over."""
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / ".tmp-ckpt-123").write_bytes(b"half")
    assert main(["train", *SMALL, "--checkpoint-every", "0", "--out", str(run)]) == 0
    assert (run / "qtable.npz").exists() and not list(tmp_path.glob("run.previous-*"))


# --------------------------------------------------------------- one Q-table loader


@pytest.fixture
def tables(tmp_path):
    """The same table as a run folder, an .npz, a .csv and a .json."""
    run = tmp_path / "run"
    run.mkdir()
    save_qtable(str(run / "qtable.npz"), TABLE)
    save_qtable(str(tmp_path / "q.npz"), TABLE)
    (tmp_path / "q.csv").write_text(qtable_csv(TABLE))
    (tmp_path / "q.json").write_text(json.dumps(qtable_json(TABLE)))
    return {"folder": run, "npz": tmp_path / "q.npz", "csv": tmp_path / "q.csv", "json": tmp_path / "q.json"}


def test_the_loader_reads_all_four_to_the_same_table(tables):
    for kind, path in tables.items():
        assert load_qtable_any(str(path)).tobytes() == TABLE.tobytes(), kind  # exact: repr(float) in CSV, JSON
        assert parse_qtable_bytes(path.read_bytes() if path.is_file() else (path / "qtable.npz").read_bytes()
                                  ).tobytes() == TABLE.tobytes()
    assert load_qtable_any(tables["folder"]).tobytes() == TABLE.tobytes()  # a Path too


def test_the_upload_and_the_cli_share_the_loader():
    from app import uploads
    from app.commands import experiment

    assert uploads.parse_qtable(qtable_csv(TABLE).encode()).tobytes() == TABLE.tobytes()
    assert uploads.sniff is qfile.sniff and uploads.FORMATS == ("npz", "csv", "json")
    assert "load_qtable_any" in experiment._load_q.__code__.co_names


def test_evaluate_and_experiment_take_every_form(tables, tmp_path, capsys):
    from app.commands.experiment import _load_q

    summaries = {}
    for kind, path in tables.items():
        assert main(["evaluate", "--controller", "learned", "--qtable", str(path), "--episodes", "12",
                     "--json"]) == 0
        got = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        got.pop("seconds", None)
        summaries[kind] = got
        assert _load_q(str(path)).tobytes() == TABLE.tobytes()
    assert all(s == summaries["npz"] for s in summaries.values()), summaries
    out = tmp_path / "t1"
    assert main(["experiment", "table1", "--qtable", str(tables["json"]), "--episodes", "4", "--out", str(out),
                 "--json"]) == 0
    assert (out / "table1.csv").exists()


def _npz(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _bad_files(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    """name -> (the path given to --qtable, a word the refusal must hold)."""
    nan = TABLE.copy()
    nan[4, 2] = np.nan
    labels = qtable_csv(TABLE).replace(S.LABELS[3], S.LABELS[10], 1)
    files = {
        "wrong shape.npz": (_npz(q=np.zeros((10, 9))), "shape"),
        "nan.npz": (_npz(q=nan), "NaN"),
        "nan.csv": (qtable_csv(nan).encode(), "NaN"),
        "nan.json": (json.dumps(qtable_json(nan)).encode(), "NaN"),
        "pickled.npz": (_npz(q=np.array([[object()] * 9] * S.N_STATES, dtype=object)), "holds pickled"),
        "table.pkl": (pickle.dumps(TABLE), "pickle"),
        "labels.csv": (labels.encode(), "label"),
        "truncated.npz": (qfile.qtable_npz_bytes(TABLE)[:3000], "truncated"),
        "empty.npz": (b"", "empty"),
        "junk.bin": (bytes(range(256)) * 4, "not a Q-table file"),
        "huge.csv": (b"x" * (qfile.MAX_QTABLE_BYTES + 10), "larger"),
    }
    out = {}
    for name, (data, word) in files.items():
        (tmp_path / name).write_bytes(data)
        out[name] = (tmp_path / name, word)
    (tmp_path / "no table").mkdir()
    out["folder without qtable.npz"] = (tmp_path / "no table", "without qtable.npz")
    (tmp_path / "odd run" / "qtable.npz").mkdir(parents=True)
    out["qtable.npz is a folder"] = (tmp_path / "odd run", "a folder, not a Q-table file")
    out["missing"] = (tmp_path / "missing.npz", "no such file")
    os.symlink(tmp_path / "gone.npz", tmp_path / "link.npz")
    out["broken link"] = (tmp_path / "link.npz", "broken link")
    return out


def test_every_bad_table_is_refused_in_one_line_naming_the_file(tmp_path):
    """Through the real command line: exit code 2, one line on stderr, no traceback."""
    bad = _bad_files(tmp_path)
    for name, (path, word) in bad.items():
        r = lemsoccer("evaluate", "--controller", "learned", "--qtable", path, "--episodes", "2")
        shown = str(path / "qtable.npz") if name == "qtable.npz is a folder" else str(path)
        assert_one_line_refusal(r, "evaluate", shown, word)
    out = tmp_path / "exp"
    for name, experiment in (("pickled.npz", "table2"), ("labels.csv", "table1"), ("missing", "sim2real"),
                             ("folder without qtable.npz", "delay")):
        path, word = bad[name]
        r = lemsoccer("experiment", experiment, "--qtable", path, "--episodes", "2", "--out", out)
        assert_one_line_refusal(r, "experiment", str(path), word)
    assert not out.exists()  # refused before --out is made
    good = tmp_path / "good.npz"
    save_qtable(str(good), TABLE)
    r = lemsoccer("experiment", "delay", "--qtable", good, "--qtable-delayed", bad["nan.json"][0], "--out",
                  tmp_path / "exp")
    assert_one_line_refusal(r, "experiment", "nan.json", "NaN")


def test_the_loader_refuses_each_bad_file_with_a_one_line_value_error(tmp_path):
    for name, (path, word) in _bad_files(tmp_path).items():
        with pytest.raises(ValueError) as info:
            load_qtable_any(str(path))
        msg = str(info.value)
        assert word in msg and "\n" not in msg and str(path) in msg, (name, msg)
        assert "allow_pickle" not in msg, msg  # numpy's own words never leak


def test_a_permission_error_is_one_line(tmp_path, capsys, monkeypatch):
    path = tmp_path / "q.npz"
    save_qtable(str(path), TABLE)

    def refuse(file, *args, **kwargs):
        raise PermissionError(13, "Permission denied", str(file))

    monkeypatch.setattr(qfile, "open", refuse, raising=False)  # as root a chmod 000 file still reads
    for argv in (["evaluate", "--controller", "learned", "--episodes", "2"], ["experiment", "table2", "--episodes",
                                                                              "2", "--out", str(tmp_path / "o")]):
        assert main([*argv, "--qtable", str(path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [f"lemsoccer {argv[0]}: error: {path}: permission denied"], err
    if os.geteuid() != 0:
        monkeypatch.undo()
        path.chmod(0)
        r = lemsoccer("evaluate", "--controller", "learned", "--qtable", path, "--episodes", "2")
        assert_one_line_refusal(r, "evaluate", str(path), "permission denied")


# --------------------------------------------------------------- the package


def _setuptools_version() -> tuple[int, ...]:
    import setuptools

    return tuple(int(x) for x in re.findall(r"\d+", setuptools.__version__)[:2])


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    """The wheel of a clean copy of the source (pip wheel, no build isolation: no download)."""
    if _setuptools_version() < (77,):
        pytest.skip("needs setuptools>=77 (the test extra asks for it: pip install -e '.[test]')")
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in ("app", "core", "static", "lessons"):
        shutil.copytree(ROOT / name, src / name, ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
                        "-w", str(tmp / "dist"), str(src)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    found = list((tmp / "dist").glob("lem_soccer-*.whl"))
    assert len(found) == 1, found
    return found[0], r.stdout + r.stderr, src


def test_the_wheel_holds_the_dashboard_under_the_package(wheel):
    path, log, src = wheel
    names = zipfile.ZipFile(path).namelist()
    for asset in sorted(p.name for p in (src / "static").iterdir() if p.is_file()):
        assert f"app/static/{asset}" in names, asset
    assert "app/static/index.html" in names
    assert "app/lessondata/2-deviation.json" in names and not any(n.startswith("lessons/") for n in names)
    assert not [n for n in names if n.startswith("static/")], names  # nothing at site-packages/static
    tops = {n.split("/")[0] for n in names} - {"app", "core"}
    assert len(tops) == 1 and tops.pop().endswith(".dist-info"), names
    code = {str(p.relative_to(src)) for d in ("app", "core") for p in (src / d).rglob("*.py")}
    assert code <= set(names), sorted(code - set(names))  # every module (pyproject lists the packages)
    meta = zipfile.ZipFile(path).read(next(n for n in names if n.endswith("/METADATA"))).decode()
    assert "License-Expression: MIT" in meta
    assert "Provides-Extra: video" in meta and re.search(r"Requires-Dist: moviepy>=1\.0; extra == .video.", meta)
    assert "deprecat" not in log.lower(), log  # e.g. the licence as a TOML table


def test_an_installed_wheel_finds_and_serves_its_page(wheel, tmp_path):
    """pip install (not editable) into a fresh venv; from a folder outside the repo the app's
    static folder is site-packages/app/static and GET / serves its index.html."""
    path, _, src = wheel
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=60)
    py = venv / "bin" / "python"
    r = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "--no-index", "-q",
                        str(path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    assert (site / "app" / "static" / "index.html").is_file() and not (site / "static").exists()
    # the dependencies (fastapi, numpy ...) from this interpreter's site-packages, after the wheel's own
    # (a path in a .pth is appended; the .pth files in that folder, the editable install's, are not run)
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (site / "zz_deps.pth").write_text("\n".join(sorted(deps)) + "\n")
    probe = (
        "import json, app, app.api.routers.pages as pages\n"
        "from fastapi.testclient import TestClient\n"
        "from app.api import create_app\n"
        "from app.services import Services\n"
        "from app.settings import ServeSettings, TrainSettings\n"
        "s = Services(ServeSettings(viser=False, autostart=False), TrainSettings(fields=4))\n"
        "with TestClient(create_app(services=s)) as c:\n"
        "    page, js = c.get('/'), c.get('/static/dashboard.js')\n"
        "    lessons = c.get('/api/lessons').json()['lessons']\n"
        "import app.lessons\n"
        "print(json.dumps({'app': app.__file__, 'static': str(pages.STATIC_DIR), 'page': page.status_code,\n"
        "                  'html': page.text, 'js': js.status_code, 'lessons': [x['id'] for x in lessons],\n"
        "                  'lesson_folder': str(app.lessons.lesson_folder())}))\n"
    )
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "LEMSOCCER_STATIC_DIR")}
    r = subprocess.run([str(py), "-c", probe], capture_output=True, text=True, timeout=120, cwd=outside, env=env)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert Path(got["app"]).resolve() == (site / "app" / "__init__.py").resolve()  # the installed copy, not the repo
    assert Path(got["static"]).resolve() == (site / "app" / "static").resolve()
    assert got["page"] == 200 and got["html"] == (src / "static" / "index.html").read_text()
    assert got["js"] == 200
    assert Path(got["lesson_folder"]).resolve() == (site / "app" / "lessondata").resolve()
    assert got["lessons"] and "2" in got["lessons"]  # the lessons ship inside the package


def test_pyproject_lists_every_package():
    tomllib = pytest.importorskip("tomllib")
    from setuptools import find_packages

    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert set(conf["packages"]) == set(find_packages(str(ROOT), include=["core*", "app*"])) | {"app.static", "app.lessondata"}
    assert conf["package-dir"] == {"app.static": "static", "app.lessondata": "lessons"}


def test_the_checkout_finds_the_top_level_static_folder():
    from app.api.routers import pages

    assert not (ROOT / "app" / "static").exists()  # the repo keeps static/ at the top
    if not os.environ.get("LEMSOCCER_STATIC_DIR"):
        assert pages.static_dir() == ROOT / "static"
        assert (pages.STATIC_DIR / "index.html").is_file()
