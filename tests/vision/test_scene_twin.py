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


def test_the_object_size_is_measured_not_assumed(rig, segmenter, twin_frames):
    """The nominal size the fit starts from is off by 1 cm in every extent: the estimate is the object's."""
    wrong = Apparatus(object_size=(0.06, 0.04, 0.09))
    est = scene_from_frame(rig, segmenter, twin_frames["scene_left"], twin_frames["scene_right"], wrong)
    assert np.abs(np.subtract(est.object_size, default().object.size)).max() < 0.0015
    assert np.linalg.norm(np.subtract(est.object_position[:2], default().object.position)) < 0.002


def test_the_bar_is_seen_when_it_is_there_and_missed_when_it_is_not(rig, segmenter, twin_frames):
    assert scene_from_frame(rig, segmenter, twin_frames["scene_left"], twin_frames["scene_right"], Apparatus()).bar
    _, left, right = twin_frames.demo("FG-AT-high-nobar")  # the demonstrator's bridge: the bar removed
    est = scene_from_frame(rig, segmenter, left[0], right[0], Apparatus())
    assert not est.bar
    assert est.bar_top == pytest.approx(default().bridge.bar_height + default().bridge.thickness, abs=0.005)


def test_the_bar_is_seen_at_the_services_resolution(rig, segmenter, twin_frames):
    """The twin service's 320 x 240 frames (robot in view): the same verdict at half the resolution."""
    small = rig.scaled(320, 240)
    est = scene_from_frame(small, segmenter, twin_frames["sim_scene_left"], twin_frames["sim_scene_right"], Apparatus())
    assert est.bar and est.object_size is not None


def test_tracking_estimates_the_scene_without_reading_the_scenario(rig, twin_frames, monkeypatch):
    """Tracking as the service runs it (FrameTracker, the nominal Apparatus) with every way to the
    scenario's truth trapped (tests/truth_guard.py): the scene, object size and bar come from the images."""
    from services.nodes.tracking import FrameTracker, scene_message
    from tests.truth_guard import no_truth

    truth = default()
    tracker = FrameTracker(rig, Apparatus())
    no_truth(monkeypatch)
    tracker._pair(0, 0.0, twin_frames["scene_left"], twin_frames["scene_right"])
    msg = scene_message(tracker.scene, 0.0)
    assert msg.bar and np.abs(np.subtract(msg.object_size, truth.object.size)).max() < 0.0015
    assert np.linalg.norm(np.subtract(msg.object_position[:2], truth.object.position)) < 0.002
