"""Train's parameters are declared once, in ``TrainConfig``: the ``lemsoccer train`` flags
and the dashboard's ``TrainSettings`` are generated from its fields (app/train_fields.py),
so a new field is a new flag and a new setting. And ``ServeSettings.from_env`` reads
``LEMSOCCER_*`` variables through pydantic-settings."""
from __future__ import annotations

import argparse
from dataclasses import fields

import pytest
from pydantic import ValidationError

from app.cli import build_parser
from app.settings import CONFIG_SETTINGS, ServeSettings, SettingsPatch, TrainSettings, settings_models
from app.train_fields import DASHBOARD_ONLY, EXTRAS, add_config_flags
from core.learning.config import FIELD_DOCS, TrainConfig, config_fields
from core.learning.lem import CURRICULA
from core.perception.factory import MAPPERS, NOISES

NOT_CONFIG_FLAGS = {"help", "resume", "out", "overwrite", "progress_every", "json", "quiet"}
FLAG_DEFAULTS = {"workers": 2, "checkpoint_every": 5_000_000}  # train's own, not TrainConfig's
HEADLESS_ONLY = {name for name, extra in EXTRAS.items() if not extra.dashboard}


def train_parser() -> argparse.ArgumentParser:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices["train"]


def actions(parser) -> dict[str, argparse.Action]:
    return {a.dest: a for a in parser._actions}


def config_names() -> set[str]:
    return {f.name for f in fields(TrainConfig)}


def test_every_config_field_is_a_train_flag_and_nothing_else_is():
    flags = actions(train_parser())
    assert set(flags) - NOT_CONFIG_FLAGS == config_names()
    d = TrainConfig()
    for name in config_names():
        a = flags[name]
        assert a.option_strings == ["--" + name.replace("_", "-")]
        assert a.default == FLAG_DEFAULTS.get(name, getattr(d, name)), name
        assert FIELD_DOCS[name].rstrip(".") in a.help.replace("%%", "%"), name
    assert flags["curriculum"].choices == list(CURRICULA)
    assert flags["mapper"].choices == list(MAPPERS) and flags["noise"].choices == list(NOISES)
    assert flags["stop_after"].type is int and flags["stop_after"].default is None
    assert flags["alpha"].type is float and flags["delay_frames"].type is int
    for spelled in ("--curriculum", "--steps", "--seed", "--fields", "--workers", "--mapper", "--noise",
                    "--delay-frames", "--alpha", "--gamma", "--dt", "--stop-after", "--explore-epsilon",
                    "--checkpoint-every"):
        assert spelled in train_parser()._option_string_actions, spelled


def test_every_config_field_is_a_setting_unless_headless_only():
    assert HEADLESS_ONLY <= config_names() and set(EXTRAS) <= config_names()  # no stale rows
    offered = config_names() - HEADLESS_ONLY
    assert offered <= set(TrainSettings.model_fields)
    assert set(CONFIG_SETTINGS) == offered
    assert set(TrainSettings.model_fields) == offered | set(DASHBOARD_ONLY) == set(SettingsPatch.model_fields)
    d = TrainSettings()
    for name in offered:
        assert getattr(d, name) == getattr(TrainConfig(), name), name
        assert TrainSettings.model_fields[name].description == FIELD_DOCS[name]
    assert (d.mode, d.policy) == ("fast", "learn")


def test_the_settings_keep_their_ranges_and_messages():
    for bad, words in (({"alpha": 0.0}, "greater than 0"), ({"alpha": 2.0}, "less than or equal to 1"),
                       ({"gamma": 1.0}, "less than 1"), ({"dt": 0}, "greater than or equal to 1"),
                       ({"fields": 4097}, "less than or equal to 4096"), ({"seed": -1}, "greater than or equal to 0"),
                       ({"curriculum": "hard-first"}, "'lem-goal-size', 'lem-ball-position' or 'none'"),
                       ({"mapper": "sonar"}, "'geometric' or 'vision'"), ({"noise": "x"}, "'none' or 'paper'"),
                       ({"mode": "slow"}, "'watch' or 'fast'"), ({"warp": 9}, "Extra inputs are not permitted")):
        for model in (TrainSettings, SettingsPatch):
            with pytest.raises(ValidationError, match=words):
                model.model_validate(bad)
    assert TrainSettings(fields=4096, seed=2**32 - 1, alpha=1.0).fields == 4096
    assert SettingsPatch(alpha=0.1, mode="watch").changes() == {"alpha": 0.1, "mode": "watch"}
    assert TrainSettings().merged({"dt": 7}).dt == 7


NEW = [("new_knob", float, 0.5, "A knob added to TrainConfig later."),
       ("new_limit", int | None, None, "Another one, optional.")]


def test_a_new_config_field_becomes_a_flag_and_a_setting():
    parser = argparse.ArgumentParser()
    dests = add_config_flags(parser, config_fields() + NEW)
    assert dests == [name for name, *_ in config_fields()] + ["new_knob", "new_limit"]
    flags = actions(parser)
    assert flags["new_knob"].option_strings == ["--new-knob"] and flags["new_knob"].default == 0.5
    assert flags["new_knob"].type is float and "added to TrainConfig later" in flags["new_knob"].help
    assert flags["new_limit"].type is int and flags["new_limit"].default is None
    assert parser.parse_args(["--new-knob", "0.25", "--new-limit", "3"]).new_knob == 0.25
    settings, patch = settings_models(config_fields() + NEW)
    assert settings().new_knob == 0.5 and settings().new_limit is None
    assert settings.model_fields["new_knob"].description == "A knob added to TrainConfig later."
    assert patch(new_knob=0.75).changes() == {"new_knob": 0.75}
    assert set(settings.model_fields) == set(TrainSettings.model_fields) | {"new_knob", "new_limit"}


def test_serve_settings_from_the_environment(monkeypatch):
    monkeypatch.setenv("LEMSOCCER_PORT", "8123")
    monkeypatch.setenv("LEMSOCCER_VISER", "0")
    monkeypatch.setenv("LEMSOCCER_SNAPSHOT_HZ", "")  # empty: the default
    monkeypatch.setenv("LEMSOCCER_RUN_DIR", "runs/elsewhere")
    s = ServeSettings.from_env(autostart=False, port=None)  # None: not given, the environment's
    assert (s.port, s.viser, s.snapshot_hz, s.run_dir, s.autostart) == (8123, False, 5.0, "runs/elsewhere", False)
    assert type(s) is ServeSettings
    assert ServeSettings.from_env(port=9000).port == 9000
    assert ServeSettings().port == 8000 and ServeSettings().viser  # only from_env reads the environment
    monkeypatch.setenv("LEMSOCCER_PORT", "not-a-port")
    with pytest.raises(ValidationError, match="ServeSettings"):
        ServeSettings.from_env()
