"""The demonstrator's bridge, seen on demonstrations rendered by the twin: whether the bar lay on the
pillars for the human (DemonstrationTracker.bar), judged from the first pairs until the lift and kept.
Cognition copies the means at once only where it is the robot's own bridge (experiments 1 and 2), and
holds them for the goal where it is not (experiment 3: the bar removed for the human)."""

import numpy as np
import pytest

from services.vision.pipeline import DemonstrationTracker
from services.vision.scene import Apparatus
from twin.scenario import default

from .conftest import DEMOS
from .test_classify_twin import scene  # noqa: F401  (the module's scene fixture)


def bars(rig, segmenter, estimate, frames, noise=0.0):
    """DemonstrationTracker.bar after every pair of one demonstration, and whether the lift was seen by then."""
    tracker = DemonstrationTracker(rig, segmenter, estimate, Apparatus.of(default()))
    rng = np.random.default_rng(3)
    out = []
    for t, left, right in zip(*frames):
        if noise:
            left, right = (np.clip(im + rng.normal(0, noise, im.shape), 0, 255).astype(np.uint8) for im in (left, right))
        tracker.add(float(t), left, right)
        out.append((tracker.bar, tracker.stream.lifted))
    return out


@pytest.mark.parametrize("noise", [0.0, 6.0])
@pytest.mark.parametrize("demo_id", list(DEMOS))
def test_the_demonstrators_bar_is_judged_at_the_start_and_never_changes(rig, segmenter, scene, twin_frames,  # noqa: F811
                                                                       demo_id, noise):
    want = DEMOS[demo_id].get("bar", True)
    rows = bars(rig, segmenter, scene, twin_frames.demo(demo_id), noise)
    assert rows[0][0] is want, rows[:3]                       # judged from the first pair
    assert all(b is want for b, _ in rows), rows               # and the same until the end
    if "occluded" not in demo_id:                              # the judgement stops at the lift (kept after);
        assert any(lifted for _, lifted in rows)               # behind the occluder no pair is judged


def test_the_robots_scene_has_its_bar_whatever_the_demonstrator_has(scene):  # noqa: F811
    assert scene.bar is True
