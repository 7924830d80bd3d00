"""The lesson files of lessons/ (app/lessons.py is their schema, docs/lessons.md how to
write one): each one is read by the schema, its settings are dashboard settings and make a
valid trainer config, each comparison makes a valid TrainConfig, each evaluation names a
table that exists; the ids are 1..7, one a file; and a broken lesson is refused with a
ValueError that names the file and the problem."""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from app.lessons import (
    MAX_COMPARISONS,
    PANELS,
    Lesson,
    comparison_config,
    load_lessons,
    read_lesson,
)
from app.session import train_config
from app.settings import MAX_FIELDS, TrainSettings
from core.learning.config import TrainConfig

ROOT = Path(__file__).resolve().parents[1]
LESSONS = ROOT / "lessons"
FILES = sorted(LESSONS.glob("*.json"))
PAGE_PANELS = set(re.findall(r'data-panel="([a-z-]+)"', (ROOT / "static" / "index.html").read_text(encoding="utf-8")))
NAME = re.compile(r"^(?P<id>[a-z0-9]+)-(?P<slug>[a-z0-9]+(?:-[a-z0-9]+)*)\.json$")


def test_the_lesson_folder_holds_the_seven_lessons():
    assert len(FILES) == 7, [p.name for p in FILES]


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_a_lesson_file_follows_the_schema(path):
    lesson = read_lesson(path)
    assert isinstance(lesson, Lesson)
    m = NAME.match(path.name)
    assert m, f"{path.name}: the name is not '<id>-<slug>.json'"
    assert m["id"] == lesson.id
    for text in (lesson.title, lesson.section, lesson.summary, lesson.see, lesson.question, lesson.answer):
        assert text == text.strip() and text
    assert re.search(r"\bpaper (\d|Fig|Table|Eqn)", lesson.answer), "the answer says which part of the paper it rests on"
    assert "/work/" not in path.read_text(encoding="utf-8")  # nothing outside the project is cited


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_a_lessons_settings_are_valid_dashboard_settings(path):
    lesson = read_lesson(path)
    settings = lesson.train_settings()
    assert isinstance(settings, TrainSettings)
    for key, value in lesson.settings.items():  # loaded as written, over the defaults
        assert getattr(settings, key) == value, key
    config = train_config(settings)
    assert isinstance(config, TrainConfig)
    assert config.fields == (1 if settings.mode == "watch" else settings.fields)
    for key in ("curriculum", "seed", "mapper", "noise", "robot", "alpha", "gamma", "dt", "actions"):
        assert getattr(config, key) == getattr(settings, key), key
    if lesson.place:  # placing needs a fixed policy on the watched field (app/session.py Session.place)
        assert settings.mode == "watch" and settings.policy != "learn"
    if lesson.comparisons:  # comparison runs are trained in fast mode only
        assert settings.mode == "fast"
        assert settings.fields * (1 + len(lesson.comparisons)) <= MAX_FIELDS  # quick enough for a class


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_each_comparison_builds_a_valid_train_config(path):
    lesson = read_lesson(path)
    settings = lesson.train_settings()
    base = train_config(settings.merged({"mode": "fast"}))
    assert len(lesson.comparisons) <= MAX_COMPARISONS
    configs = []
    for c in lesson.comparisons:
        config = comparison_config(settings, c)
        assert isinstance(config, TrainConfig) and config.validate() is config
        for key, value in c.settings.items():
            assert getattr(config, key) == value, (c.label, key)
            assert getattr(base, key) != value, f"comparison {c.label!r}: {key} is the lesson run's own"
        for key in ("fields", "seed", "steps", "mapper", "noise"):  # the same budget, fields and start
            if key not in c.settings:
                assert getattr(config, key) == getattr(base, key), (c.label, key)
        configs.append(config.to_dict())
    assert base.to_dict() not in configs  # each one differs from the lesson's run
    assert len({json.dumps(x, sort_keys=True) for x in configs}) == len(configs)  # and from each other


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_each_evaluation_names_an_existing_table(path):
    lesson = read_lesson(path)
    tables = {"learner"} | {c.label for c in lesson.comparisons}
    labels = [e.label for e in lesson.evaluations]
    assert len(set(labels)) == len(labels), "evaluation labels are the names in the results: unique"
    for e in lesson.evaluations:
        assert e.table in tables, e.label
        if e.table != "learner":
            assert e.controller == "learned"


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_each_step_points_at_a_panel_of_the_page(path):
    lesson = read_lesson(path)
    for step in lesson.steps:
        if step.panel is not None:
            assert step.panel in PANELS
            assert step.panel == "lesson" or step.panel in PAGE_PANELS, step.panel  # the lesson panel is the script's
    if lesson.evaluations:  # the button that runs them is in the lesson panel
        assert any(s.panel == "lesson" and "evaluations" in s.do for s in lesson.steps)
    if lesson.place:
        assert any(s.panel == "lesson" for s in lesson.steps)


def test_ids_are_unique_and_exactly_one_to_seven():
    ids = [read_lesson(p).id for p in FILES]
    assert len(set(ids)) == len(ids)
    lessons = load_lessons(str(LESSONS))
    assert list(lessons) == [str(i) for i in range(1, 8)]  # in this order on the page
    assert {p.name.split("-")[0] for p in FILES} == set(lessons)


def test_the_lessons_run_what_the_issue_asks():
    lessons = load_lessons(str(LESSONS))
    eye = lessons["1"]
    assert eye.place and not eye.comparisons and eye.train_settings().noise == "none"
    assert any("noise" in s.do and "paper" in s.do for s in eye.steps)
    dev = lessons["2"]
    assert dev.train_settings().actions == "state-change"
    assert any(c.settings.get("actions") == "primitive" for c in dev.comparisons)
    lem = lessons["3"]
    assert lem.train_settings().curriculum == "lem-goal-size"
    assert any(c.settings == {"curriculum": "none"} for c in lem.comparisons)
    assert {"scene", "curriculum", "curve"} <= {s.panel for s in lem.steps}
    axis = lessons["4"]
    assert any(c.settings.get("curriculum") == "lem-ball-position" for c in axis.comparisons)
    assert any("stop_after" in c.settings for c in axis.comparisons)
    gammas = {lessons["5"].train_settings().gamma} | {c.settings["gamma"] for c in lessons["5"].comparisons}
    assert gammas == {0.6, 0.8, 0.95}
    assert all(e.trajectories >= 1 for e in lessons["5"].evaluations) and len(lessons["5"].evaluations) == 3
    table2 = lessons["6"]
    assert [e.controller for e in table2.evaluations] == ["servo1", "servo2", "fuzzy", "learned"]
    assert len({e.episodes for e in table2.evaluations}) == 1 and all(e.trajectories == 1 for e in table2.evaluations)
    real = lessons["7"]
    assert real.train_settings().robot == "ideal"
    robots = [e.robot for e in real.evaluations if e.table == "learner"]
    assert robots[0] == "ideal" and {"noise", "delay", "real"} <= set(robots)
    assert robots.index("noise") < robots.index("delay") < robots.index("real")


# ------------------------------------------------------------------ broken lessons are refused
GOOD = {
    "id": "9", "title": "A lesson", "section": "5.2", "summary": "One sentence.",
    "settings": {"curriculum": "lem-goal-size", "fields": 16},
    "steps": [{"do": "Press start.", "panel": "controls"}],
    "see": "Something.", "question": "Why?", "answer": "Because (paper 5.2).",
    "comparisons": [{"label": "no LEM", "settings": {"curriculum": "none"}}],
    "evaluations": [{"label": "LEM"}, {"label": "no LEM", "table": "no LEM"}],
}


def write(tmp_path, doc, name="9-test.json") -> Path:
    path = tmp_path / name
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc), encoding="utf-8")
    return path


def refused(tmp_path, doc) -> str:
    path = write(tmp_path, doc)
    with pytest.raises(ValueError) as info:
        read_lesson(path)
    message = str(info.value)
    assert path.name in message  # the file is named
    return message


def changed(**changes) -> dict:
    return {**json.loads(json.dumps(GOOD)), **changes}


def test_the_made_up_lesson_is_good_before_it_is_broken(tmp_path):
    lesson = read_lesson(write(tmp_path, GOOD))
    assert lesson.id == "9" and [c.label for c in lesson.comparisons] == ["no LEM"]
    assert comparison_config(lesson.train_settings(), lesson.comparisons[0]).curriculum == "none"


def test_an_unknown_key_is_refused(tmp_path):
    message = refused(tmp_path, changed(colour="red"))
    assert "colour" in message and "Extra inputs are not permitted" in message
    step = changed(steps=[{"do": "Press start.", "panel": "controls", "wait": 3}])
    assert "wait" in refused(tmp_path, step)


def test_a_missing_field_is_refused(tmp_path):
    doc = changed()
    del doc["answer"]
    assert "answer" in refused(tmp_path, doc)


@pytest.mark.parametrize("settings, word", [
    ({"gamma": 1.5}, "gamma"),
    ({"curriculum": "hardest-first"}, "curriculum"),
    ({"fields": 0}, "fields"),
    ({"stop_after": 1}, "stop_after"),  # a TrainConfig field but not a setting: it belongs in a comparison
    ({"colour": "red"}, "colour"),
])
def test_a_bad_setting_is_refused(tmp_path, settings, word):
    message = refused(tmp_path, changed(settings=settings))
    assert "settings" in message and word in message


@pytest.mark.parametrize("settings, words", [
    ({"gamma": 2.0}, ("no LEM", "gamma must be in (0, 1)")),
    ({"colour": "red"}, ("no LEM", "unknown settings colour")),
    ({"curriculum": "none", "stop_after": 1}, ("no LEM", "stop_after needs a LEM curriculum")),
    ({"stop_after": 4}, ("no LEM", "stop_after must be in 1..3")),
])
def test_a_bad_comparison_is_refused(tmp_path, settings, words):
    doc = changed(comparisons=[{"label": "no LEM", "settings": settings}], evaluations=[])
    message = refused(tmp_path, doc)
    for w in words:
        assert w in message


def test_an_evaluation_naming_a_missing_comparison_is_refused(tmp_path):
    doc = changed(evaluations=[{"label": "ghost", "table": "gamma 0.6"}])
    message = refused(tmp_path, doc)
    assert "'gamma 0.6'" in message and "neither 'learner' nor a comparison" in message and "no LEM" in message
    doc = changed(comparisons=[], evaluations=[{"label": "ghost", "table": "no LEM"}])
    assert "(none)" in refused(tmp_path, doc)


def test_a_baseline_on_a_comparisons_table_is_refused(tmp_path):
    doc = changed(evaluations=[{"label": "servo", "controller": "servo1", "table": "no LEM"}])
    assert "controller 'learned'" in refused(tmp_path, doc)


def test_place_without_watch_mode_is_refused(tmp_path):
    doc = changed(place=True, comparisons=[], evaluations=[])
    assert "place needs mode 'watch'" in refused(tmp_path, doc)
    ok = changed(place=True, comparisons=[], evaluations=[], settings={"mode": "watch", "policy": "greedy"})
    assert read_lesson(write(tmp_path, ok)).place


def test_repeated_or_reserved_comparison_labels_are_refused(tmp_path):
    twice = [{"label": "no LEM", "settings": {"curriculum": "none"}}, {"label": "no LEM", "settings": {"gamma": 0.6}}]
    assert "unique" in refused(tmp_path, changed(comparisons=twice, evaluations=[]))
    learner = [{"label": "learner", "settings": {"gamma": 0.6}}]
    assert "not 'learner'" in refused(tmp_path, changed(comparisons=learner, evaluations=[]))


def test_too_many_comparisons_and_bad_values_are_refused(tmp_path):
    many = [{"label": f"gamma 0.{i}", "settings": {"gamma": i / 10}} for i in range(1, MAX_COMPARISONS + 2)]
    assert "comparisons" in refused(tmp_path, changed(comparisons=many, evaluations=[]))
    assert "panel" in refused(tmp_path, changed(steps=[{"do": "Look.", "panel": "sidebar"}]))
    assert "steps" in refused(tmp_path, changed(steps=[]))
    assert "robot" in refused(tmp_path, changed(evaluations=[{"label": "moon", "robot": "moon"}]))
    assert "episodes" in refused(tmp_path, changed(evaluations=[{"label": "many", "episodes": 10**6}]))
    assert "label" in refused(tmp_path, changed(evaluations=[{"label": "a;b"}]))


def test_a_file_that_is_not_json_is_refused(tmp_path):
    assert "not JSON" in refused(tmp_path, '{"id": "9",')


def test_a_repeated_id_stops_the_folder_from_loading(tmp_path):
    write(tmp_path, GOOD, "9-one.json")
    write(tmp_path, GOOD, "9-two.json")
    with pytest.raises(ValueError, match="9-two.json: lesson id '9' is used twice"):
        load_lessons(str(tmp_path))
