"""Frames as the twin service renders them (robot in view, 320 x 240), tracked with the 640 x 480
calibration binned: the stack's own configuration."""

import numpy as np
import pytest

from bus.messages import Evidence
from services.nodes import camera
from services.nodes.tracking import FrameTracker
from services.vision.scene import Apparatus
from twin import layout
from twin.scenario import default

from .conftest import SIM_DEMO


@pytest.fixture(scope="module")
def evidence(rig, twin_frames):
    tr = FrameTracker(rig, Apparatus.of(default()))
    frames = [(0.0, twin_frames["sim_scene_left"], twin_frames["sim_scene_right"])]
    frames += list(zip(0.5 + twin_frames["demo_sim_t"], twin_frames["demo_sim_left"], twin_frames["demo_sim_right"]))
    out = []
    for i, (t, left, right) in enumerate(frames):
        tr.push(camera.encode_frame("left", i, float(t), left))
        out.append(tr.push(camera.encode_frame("right", i, float(t), right)))
    return tr, out


def test_every_pair_gives_evidence(evidence):
    tr, out = evidence
    assert all(isinstance(e, Evidence) for e in out)
    assert tr.counters["pairs"] == len(out) and tr.rig.left.width == 320


def test_the_scene_is_within_1cm_with_the_robot_in_view(evidence):
    scene, s = evidence[0].scene, default()
    assert np.linalg.norm(np.subtract(scene.bridge_position, s.bridge.position)) < 0.01
    for goal in ("high", "low"):
        assert np.linalg.norm(np.subtract(scene.targets[goal].position, s.targets[goal].position)) < 0.01
        assert scene.targets[goal].height == pytest.approx(layout.surface_height(s, goal), abs=0.01)
    assert np.linalg.norm(np.subtract(scene.object_position, layout.object_start(s))) < 0.01


def test_the_demonstration_is_classified(evidence):
    last = evidence[1][-1]
    assert (last.grip, last.transport, last.goal) == (SIM_DEMO["grip"], SIM_DEMO["transport"], SIM_DEMO["goal"])
    assert min(last.grip_confidence, last.transport_confidence, last.goal_confidence) > 0.5
