"""The via-point imitator's path: what it extracts from a tracked demonstration and how its arm follows it.

The tracks here are the demonstrator's true hand path (twin.demo_plan) sampled at the camera's 10 fps
with a few mm of noise, as tracking would report it; the physics of executing them is in tests/e2e/test_stack.py.
"""

import numpy as np
import pytest

from bus.messages import Evidence
from planner import follow, robot
from planner.collision import scene_from
from twin.layout import workspace_of
from planner.robot import HOME
from services.protocol.viapoint import demonstrated_path
from twin import demo_plan, layout
from twin.scenario import default


def track(scenario, noise=0.001, seed=0):
    """Evidence per 0.1 s frame of `scenario`'s demonstration: hand and object positions while visible."""
    plan = demo_plan.plan(scenario)
    rng = np.random.default_rng(seed)
    start = layout.object_start(scenario)
    out, obj = [], start
    for i, t in enumerate(np.arange(0.0, plan.duration + 0.5, 0.1)):
        hidden = plan.occlusion == "after-grasp" and t >= plan.grasp_time
        if plan.holding(t):
            obj = plan.object_pose(t)[:3, 3]
        hand = plan.hand_pose(t)[:3, 3] + rng.normal(0, noise, 3)
        grip = plan.grip if t >= plan.grasp_time - 0.6 else None
        out.append(Evidence(t=t, index=i, grip=grip, grip_confidence=0.9 if grip else 0.0, grip_visible=grip is not None,
                            transport=None, transport_confidence=0.0, transport_visible=False, goal=None,
                            goal_confidence=0.0, goal_visible=False, color="red", color_confidence=1.0,
                            hand=None if hidden else list(hand),
                            object=None if hidden else list(obj + rng.normal(0, noise, 3))))
    return out


PG_HIGH = default().with_demonstration(grip="PG", transport="AT", goal="high")


def test_the_copied_path_carries_the_object_from_its_start_to_where_the_human_put_it():
    p = demonstrated_path(track(PG_HIGH))
    assert p.complete and p.grip == "PG"
    assert np.linalg.norm(p.carried[0] - layout.object_start(PG_HIGH)) < 0.01
    assert np.linalg.norm(p.carried[-1] - layout.place_position(PG_HIGH, "high")) < 0.012
    bar_top = PG_HIGH.bridge.bar_height + PG_HIGH.bridge.thickness
    assert p.carried[:, 2].max() > bar_top + PG_HIGH.object.size[2] / 2  # it flew over the bar, as shown
    assert len(p.approach) >= 2 and p.approach[0, 2] > p.carried[0, 2] + 0.1  # came down from above
    steps = np.linalg.norm(np.diff(p.carried, axis=0), axis=1)
    assert steps[:-1].min() >= 0.015  # thinned to SPACING_M (the release point is always kept)


def test_an_act_hidden_after_the_grasp_leaves_nothing_to_follow():
    for grip, transport, goal in (("FG", "BT", "low"), ("PG", "AT", "high")):
        sc = default().with_demonstration(grip=grip, transport=transport, goal=goal, occlusion="after-grasp")
        p = demonstrated_path(track(sc))
        assert not p.complete and p.grip == grip and "no path to follow" in p.missing and len(p.carried) == 0


def test_no_grasp_seen_means_nothing_to_copy():
    evs = [Evidence(**{**e.__dict__, "grip": None, "grip_visible": False}) for e in track(PG_HIGH)]
    assert demonstrated_path(evs).missing == "no grasp was seen"


@pytest.fixture(scope="module")
def model():
    return robot.load_or_default()


def test_the_arm_follows_the_seen_pg_path_without_touching_the_scene(model):
    p = demonstrated_path(track(PG_HIGH))
    scene = scene_from(workspace_of(PG_HIGH), object_at=None)
    r = follow.follow_act(model, "PG", PG_HIGH.object.size, p.approach, p.carried, p.withdraw, HOME, scene)
    assert r.ok, r.reason
    tr = r.trajectory
    assert np.all(np.diff(tr.times) > 0) and tr.close_at < tr.open_at <= tr.duration
    i_close = int(np.searchsorted(tr.times, tr.close_at))
    i_open = int(np.searchsorted(tr.times, tr.open_at))
    assert np.array_equal(tr.q[i_close], tr.q[i_close + 1]) and np.array_equal(tr.q[i_open], tr.q[i_open + 1])


def test_copying_the_fg_path_the_human_took_without_the_bar_drives_the_hand_into_the_robots_bar(model):
    sc = default().with_demonstration(grip="FG", transport="AT", goal="high", bar=False)
    p = demonstrated_path(track(sc))
    scene = scene_from(workspace_of(sc), object_at=None)  # the robot's bar is there
    r = follow.follow_act(model, "FG", sc.object.size, p.approach, p.carried, p.withdraw, HOME, scene)
    assert r.ok  # it has IK: the copy is executed, and runs into the bar (the twin's physics, test_stack)
    from planner.act import prepare_act

    assert not prepare_act(model, workspace_of(sc), "FG", "AT", "high").ok  # no collision-free FG place posture exists
