"""The goal as early as it is visible, on demonstrations rendered by the twin (issue 12's race): the carried
object's heading names the demonstrated goal before the release and never the other; until then the goal
is pending; behind the occluder no goal is ever reported and the goal stops pending."""

import pytest

from services.vision.pipeline import DemonstrationTracker
from services.vision.scene import Apparatus
from twin.scenario import default

from .conftest import DEMOS, FPS
from .test_classify_twin import scene  # noqa: F401  (the module's scene fixture)

VISIBLE = [d for d in DEMOS if "occluded" not in d]


def stream(rig, segmenter, estimate, frames):
    """(t, goal label, confidence, pending, object seen) after every frame of one demonstration."""
    tracker = DemonstrationTracker(rig, segmenter, estimate, Apparatus.of(default()))
    out = []
    for t, left, right in zip(*frames):
        obs = tracker.add(float(t), left, right)
        c = tracker.classify()
        out.append((float(t), c.goal.label, c.goal.confidence, c.goal_pending, obs.position("object") is not None))
    return out


@pytest.fixture(scope="module")
def streams(rig, segmenter, scene, twin_frames):  # noqa: F811
    return {d: stream(rig, segmenter, scene, twin_frames.demo(d)) for d in DEMOS}


def _release(twin_frames, demo_id):
    from twin import demo_plan

    s = default().with_demonstration(**DEMOS[demo_id])
    plan = demo_plan.plan(s)
    return next(seg.t0 for seg in plan.segments if seg.phase == "release")


@pytest.mark.parametrize("demo_id", VISIBLE)
def test_the_heading_names_the_demonstrated_goal_before_the_release_and_never_another(streams, twin_frames,
                                                                                     demo_id):
    rows = streams[demo_id]
    goal = DEMOS[demo_id]["goal"]
    labels = [r[1] for r in rows if r[1] is not None]
    assert labels and set(labels) == {goal}, rows
    first = next(r for r in rows if r[1] is not None)
    assert first[0] < _release(twin_frames, demo_id) - 1 / FPS, (first, rows)
    assert first[2] < 1.0


@pytest.mark.parametrize("demo_id", VISIBLE)
def test_the_goal_is_pending_from_the_first_sight_of_the_object_until_it_is_named(streams, demo_id):
    rows = streams[demo_id]
    seen = next(i for i, r in enumerate(rows) if r[4])
    named = next(i for i, r in enumerate(rows) if r[1] is not None)
    assert all(r[3] for r in rows[seen + 2:named]), rows[seen:named + 1]
    assert not any(r[3] for r in rows[named:])


def test_behind_the_occluder_no_goal_leaks_and_the_goal_stops_pending(streams):
    rows = streams["FG-BT-low-occluded"]
    assert all(r[1] is None for r in rows), rows
    assert not rows[-1][3]
    hidden = next(i for i, r in enumerate(rows) if i > 3 and not r[4] and all(not x[4] for x in rows[i:]))
    assert not any(r[3] for r in rows[hidden + 3:])
