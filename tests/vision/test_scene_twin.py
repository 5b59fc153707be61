"""Scene estimation from frames rendered by the twin: markers and object within 1 cm of the truth."""

import numpy as np
import pytest

from services.vision.pipeline import scene_from_frame
from services.vision.scene import Apparatus, NotVisible, identify_markers
from twin import layout
from twin.scenario import default


@pytest.fixture(scope="module")
def scene(rig, segmenter, twin_frames):
    return scene_from_frame(rig, segmenter, twin_frames["scene_left"], twin_frames["scene_right"],
                            Apparatus.of(default()))


def test_bridge_position_and_bar_heights_are_within_1cm(scene):
    s = default()
    assert np.linalg.norm(np.subtract(scene.bridge_position, s.bridge.position)) < 0.01
    assert scene.bar_height == pytest.approx(s.bridge.bar_height, abs=0.01)
    assert scene.bar_top == pytest.approx(s.bridge.bar_height + s.bridge.thickness, abs=0.01)


def test_object_centre_and_colour(scene):
    assert np.linalg.norm(np.subtract(scene.object_position, layout.object_start(default()))) < 0.01
    assert scene.object_color == "red" and scene.object_color_confidence > 0.9


@pytest.mark.parametrize("goal", ["low", "high"])
def test_each_seen_target_is_within_1cm(scene, goal):
    if goal in scene.missing:
        pytest.xfail(f"the {goal} target's marker is hidden from the rig (see services/vision/scene.py)")
    s = default()
    t = scene.targets[goal]
    assert np.linalg.norm(np.subtract(t.position, s.targets[goal].position)) < 0.01
    assert t.height == pytest.approx(layout.surface_height(s, goal), abs=0.01)


def test_the_pillar_markers_are_required():
    with pytest.raises(NotVisible, match="pillar"):
        identify_markers(np.array([[0.5, 0.2, 0.15]]))
    with pytest.raises(NotVisible, match="one height"):
        identify_markers(np.array([[0.5, 0.2, 0.15], [0.5, -0.2, 0.02]]))


def test_markers_are_named_by_layout_not_by_order():
    pts = np.array([[0.52, -0.04, 0.004], [0.5, -0.2, 0.15], [0.65, 0.1, 0.12], [0.5, 0.2, 0.15]])
    m = identify_markers(pts[::-1])
    assert m["pillar_left"][1] == 0.2 and m["pillar_right"][1] == -0.2
    assert m["high"][2] == 0.12 and m["low"][2] == 0.004
