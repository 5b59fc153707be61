"""Vision of a two-act sequence rendered by the twin (issue 16): both objects found by colour, the acts
opened by the hand in the demonstrated order, each act's verdicts from its own object, occlusion per act."""

import numpy as np
import pytest

from services.protocol.experiments import preset
from services.vision.scene import Apparatus
from services.vision.sequence import SequenceTracker, objects_in_frame
from twin.scenario import default

FPS = 6.0


@pytest.fixture(scope="module")
def rendered():
    """The sequence-infer test demonstration (act 0 in full, act 1 hidden after its grasp) at 640 x 480,
    with the cameras' true parameters (calibration is tested elsewhere)."""
    pytest.importorskip("sapien")
    from services.vision.stereo import PinholeCamera, StereoRig
    from twin.cameras import StereoCameras, occluder_pose
    from twin.cameras import StereoRig as TwinRig
    from twin.demonstrator import Demonstrator
    from twin.world import World

    scenario = preset("sequence-infer", default())[-1]
    world = World(scenario)
    twin_rig = TwinRig(width=640, height=480)
    cams = StereoCameras(world.scene, twin_rig)
    p = cams.parameters()
    rig = StereoRig(*(PinholeCamera(n, p[n].K, p[n].distortion, p[n].pose, p[n].width, p[n].height)
                      for n in ("left", "right")))
    first = cams.capture()
    actor = Demonstrator(world, occluder_pose(twin_rig))
    plan = actor.start()
    steps = max(1, round(1.0 / FPS / world.dt))
    frames = []
    for t in np.arange(0.0, plan.duration + 0.5, 1.0 / FPS):
        actor.update(float(t))
        world.step(steps)
        im = cams.capture()
        frames.append((float(t), im["left"], im["right"]))
    return scenario, rig, first, frames, plan


def test_both_objects_are_found_by_colour(rendered, segmenter):
    scenario, rig, first, _, _ = rendered
    seen = objects_in_frame(rig, segmenter, first["left"], first["right"], Apparatus.of(scenario))
    assert set(seen) == {"red", "blue"}
    for o in scenario.objects:
        centre, size = seen[o.color]
        assert np.linalg.norm(np.subtract(centre[:2], o.position)) < 0.02, (o.color, centre)
        assert np.abs(np.subtract(size, o.size)).max() < 0.0015, (o.color, size)
        assert centre[2] == pytest.approx(size[2] / 2)  # it stands on the table


def test_each_objects_size_is_measured_not_assumed(rendered, segmenter):
    """A wrong nominal size (the apparatus's guess) only starts the fit: each object's box is its own."""
    scenario, rig, first, _, _ = rendered
    wrong = Apparatus(object_size=(0.06, 0.04, 0.09))
    seen = objects_in_frame(rig, segmenter, first["left"], first["right"], wrong)
    for o in scenario.objects:
        assert np.abs(np.subtract(seen[o.color][1], o.size)).max() < 0.0015, (o.color, seen[o.color])


def test_each_act_has_its_object_and_its_own_verdicts(rendered, segmenter):
    from services.vision.pipeline import scene_from_frame

    scenario, rig, first, frames, plan = rendered
    ap = Apparatus.of(scenario)
    scene = scene_from_frame(rig, segmenter, first["left"], first["right"], ap)
    tracker = SequenceTracker(rig, segmenter, scene, ap, objects_in_frame(rig, segmenter, first["left"],
                                                                          first["right"], ap))
    views = [(t, tracker.add(t, left, right)) for t, left, right in frames]
    assert tracker.order == ["red", "blue"]
    opened = next(t for t, v in views if v.act == 1)
    assert plan.starts[1] < opened <= plan.grasp_time_of(1) + 1.0 / FPS  # at act 1's grasp, not before act 1
    last = {v.act: v for _, v in views}
    a0, a1 = last[0].classification, last[1].classification
    assert last[0].color == "red" and last[1].color == "blue"
    named = [v.color for _, v in views if v.act == 0]
    assert named[0] is None and set(named) == {None, "red"}  # no object named before act 0's grasp
    assert all(v.classification.color.label is None for _, v in views if v.color is None)
    assert named.index("red") == len(named) - named[::-1].index(None)  # once named, it stays
    assert (a0.grip.label, a0.transport.label) == ("PG", "AT")
    assert a0.goal.label in ("high", None)  # the high target's marker may be hidden (tests/vision)
    assert a1.grip.label == "FG" and a1.grip.visible
    assert not a1.transport.visible and not a1.goal.visible  # act 1 is hidden after its grasp


def test_tracking_publishes_every_object_and_evidence_per_act(rendered):
    from services.nodes.tracking import FrameTracker, scene_message

    scenario, rig, first, frames, _ = rendered
    tracker = FrameTracker(rig, Apparatus.of(scenario))
    assert tracker._pair(0, 0.0, first["left"], first["right"]) is not None
    scene = scene_message(tracker.scene, 0.0, tracker.objects)
    assert set(scene.objects) == {"red", "blue"} and np.abs(np.subtract(scene.object_sizes["blue"], [0.05, 0.05, 0.08])).max() < 0.0015
    evidence = [tracker._pair(i + 1, t, left, right) for i, (t, left, right) in enumerate(frames)]
    acts = [(ev.act, ev.color) for ev in evidence if ev is not None]
    assert acts[-1] == (1, "blue") and (0, "red") in acts
    assert acts[0] == (0, None) and (0, "blue") not in acts  # the nearest object is never act 0's guess
    assert all(ev.object is None for ev in evidence if ev is not None and ev.color is None)  # nor its position
    assert [a for a, _ in acts] == sorted(a for a, _ in acts)  # acts only ever open, in order
    last1 = [ev for ev in evidence if ev is not None and ev.act == 1][-1]
    assert last1.grip == "FG" and not last1.goal_visible
