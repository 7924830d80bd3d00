"""The viser scene as the dashboard embeds it: the LEM start sets drawn on the field (the
goal-size bands on the floor, the ball-position wedge with the robot), the stage named
under the field, the scene options of the panel, and the start sets as they are mapped."""
from __future__ import annotations

import numpy as np
import pytest

from app.scene import start_set_points
from app.settings import TrainSettings
from app.viewer import ViserDashboard
from app.worker import TrainingWorker
from core.learning.lem import state_sets
from core.params import Params


@pytest.fixture
def dash():
    w = TrainingWorker(TrainSettings(fields=4, dt=100))
    d = ViserDashboard(w, "127.0.0.1", 0)
    yield w, d
    d.stop()


def nodes(d) -> dict:
    return d.server.scene._handle_from_node_name


def test_the_start_sets_are_drawn_with_the_stage(dash):
    w, d = dash
    d._push(w.call("step", "primitive"), heatmap=False, curves=False)
    assert "/lem/sets" in nodes(d) and "/robot/sets" not in nodes(d)
    assert d.scene.stage_label.text.startswith("LEM stage 1/3: attempts start in S1 (goal seen Near)")
    colours = d.scene.sets.colors
    assert len(np.unique(colours, axis=0)) == 3  # S1 bright, S2 and S3 faint
    d._push(w.call("settings", {"curriculum": "lem-ball-position"}), heatmap=False, curves=False)
    assert "/robot/sets" in nodes(d) and "/lem/sets" not in nodes(d)
    assert "S1 (ball seen at the centre)" in d.scene.stage_label.text and "1/2" in d.scene.stage_label.text
    d._push(w.call("settings", {"curriculum": "none"}), heatmap=False, curves=False)
    assert "/robot/sets" not in nodes(d) and "anywhere" in d.scene.stage_label.text


def test_the_scene_options_turn_sets_and_trail_off(dash):
    w, d = dash
    d._push(w.call("step", "primitive"), heatmap=False, curves=False)
    d.gui.show_sets.value = False  # setting a value fires its callback
    assert "/lem/sets" not in nodes(d) and not d.scene.show_sets
    d.gui.show_trail.value = False
    assert d.scene.trail.visible is False
    d.gui.show_sets.value = True
    assert "/lem/sets" in nodes(d)


def test_start_set_points_follow_the_mapped_states():
    params = Params()
    points, which, attached = start_set_points("lem-goal-size", params)
    assert not attached and points.shape[1] == 3 and set(np.unique(which)) <= {-1, 0, 1, 2}
    # S1 (goal Near) lies nearer the goal than S3 (goal Far)
    near, far = points[which == 0, 1].mean(), points[which == 2, 1].mean()
    assert near > far
    assert len(state_sets("lem-goal-size")) == 3
    points, which, attached = start_set_points("lem-ball-position", params)
    assert attached and (which == 0).any() and (which == 1).any()
    centre = np.abs(points[which == 0, 1]).mean()
    side = np.abs(points[which == 1, 1]).mean()
    assert centre < side  # the centre set straight ahead, the side set to the left and right
