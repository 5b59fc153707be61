"""Classification of demonstrations rendered by the twin: grip, transport, goal, colour, occlusion."""

import numpy as np
import pytest

from services.vision.pipeline import DemonstrationTracker, scene_from_frame
from services.vision.scene import Apparatus
from twin.scenario import default

from .conftest import DEMOS

FEASIBLE = [d for d in DEMOS if "occluded" not in d]


@pytest.fixture(scope="module")
def scene(rig, segmenter, twin_frames):
    return scene_from_frame(rig, segmenter, twin_frames["scene_left"], twin_frames["scene_right"],
                            Apparatus.of(default()))


def run(rig, segmenter, scene, frames, transform=None):
    tracker = DemonstrationTracker(rig, segmenter, scene, Apparatus.of(default()))
    for t, left, right in zip(*frames):
        if transform is not None:
            left, right = transform(left), transform(right)
        tracker.add(float(t), left, right)
    return tracker.classify()


@pytest.fixture(scope="module")
def verdicts(rig, segmenter, scene, twin_frames):
    return {d: run(rig, segmenter, scene, twin_frames.demo(d)) for d in DEMOS}


@pytest.mark.parametrize("demo_id", FEASIBLE)
def test_grip_and_transport_are_classified_with_confidence(verdicts, demo_id):
    v, demo = verdicts[demo_id], DEMOS[demo_id]
    assert (v.grip.label, v.transport.label) == (demo["grip"], demo["transport"])
    assert v.grip.confidence > 0.5 and v.transport.confidence > 0.5


@pytest.mark.parametrize("demo_id", FEASIBLE)
def test_goal_is_classified_or_missing_from_the_scene(verdicts, scene, demo_id):
    v, goal = verdicts[demo_id], DEMOS[demo_id]["goal"]
    if goal in scene.missing:
        assert v.goal.label is None  # never another target in its place
        pytest.xfail(f"the {goal} target's marker is hidden from the rig (see services/vision/scene.py)")
    assert v.goal.label == goal and v.goal.confidence > 0.5


def test_object_colour(verdicts):
    assert all(v.color.label == "red" and v.color.confidence > 0.9 for v in verdicts.values())


def test_occlusion_after_the_grasp_hides_transport_and_goal_but_not_the_grip(verdicts):
    v = verdicts["FG-BT-low-occluded"]
    assert v.grip.label == "FG" and v.grip.visible
    assert not v.transport.visible and v.transport.label is None
    assert not v.goal.visible and v.goal.label is None


def darker(image):
    return (image.astype(np.float32) * 0.45).astype(np.uint8)


def noisier(image, _rng=np.random.default_rng(0)):
    return np.clip(image + _rng.normal(0.0, 12.0, image.shape), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("variant", [darker, noisier], ids=["darker", "noisier"])
@pytest.mark.parametrize("demo_id", ["PG-AT-high", "FG-BT-low"])
def test_a_degraded_view_is_right_or_uncertain_never_confidently_wrong(rig, segmenter, scene, twin_frames,
                                                                       variant, demo_id):
    v = run(rig, segmenter, scene, twin_frames.demo(demo_id), variant)
    demo = DEMOS[demo_id]
    for verdict, truth in ((v.grip, demo["grip"]), (v.transport, demo["transport"]), (v.goal, demo["goal"])):
        if verdict.label is not None and verdict.label != truth:
            assert verdict.confidence < 0.5, f"{verdict} is wrong with confidence (truth {truth})"
    assert v.grip.label == demo["grip"] or v.grip.confidence < 0.5
