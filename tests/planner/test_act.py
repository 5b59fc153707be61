"""Covert planning of whole acts in the default bridge scene: the paper's constraints, and the checks
every returned plan must pass (joint limits, speed limits, dense collision and primitive checks)."""

import dataclasses
from functools import lru_cache

import numpy as np
import pytest

from planner import robot
from planner.act import plan_act
from planner.constraint import interpolate
from planner.errors import PlannerInputError
from planner.kinematics import fk
from planner.collision import bodies
from planner.trajectory import sample
from twin import layout, scenario

SCENE = layout.workspace_of(scenario.default())  # the truth, margin 0 (the perceived path: test_perceived.py)
CASES = {
    "FG+BT low": ("FG", "BT", "low", None),
    "PG+AT high": ("PG", "AT", "high", None),
    "PG+BT low": ("PG", "BT", "low", None),
    "FG high, bar": ("FG", "AT", "high", True),
    "FG high, no bar": ("FG", "AT", "high", False),
    "FG+BT high, bar": ("FG", "BT", "high", True),
}


@pytest.fixture(scope="module")
def plans(model, net):
    @lru_cache(maxsize=None)
    def run(name):
        grip, prim, goal, bar = CASES[name]
        return plan_act(model, net, SCENE, robot.HOME, grip, prim, goal, bar=bar)
    return run


@pytest.mark.parametrize("name", ["FG+BT low", "PG+AT high", "FG high, no bar"])
def test_reaches_the_goal(plans, name):
    result = plans(name)
    assert result.ok, result.reason
    assert result.trajectory.duration > 0


def test_pg_bt_to_low_fails_for_a_geometric_reason(plans):
    result = plans("PG+BT low")
    assert not result.ok and result.trajectory is None
    assert "no collision-free place posture for PG at target low" in result.reason
    assert "bar" in result.reason  # the hand stacked on the object does not fit under the deck


def test_fg_to_high_fails_with_the_bar_and_succeeds_without(plans):
    with_bar, without = plans("FG high, bar"), plans("FG high, no bar")
    assert not with_bar.ok and "FG at target high" in with_bar.reason and "bar" in with_bar.reason
    assert not plans("FG+BT high, bar").ok  # neither primitive helps while the bar is there
    assert without.ok, without.reason


def _transport_points(model, result, which):
    path, c = result.phases["transport"]
    dense = np.concatenate([interpolate(a, b, 0.005) for a, b in zip(path[:-1], path[1:])])
    b = bodies(model, fk(model, dense), c.hand, c.held)
    i = b.box_names.index(which)
    return b.box_c[i], c.scene


def test_bt_path_passes_under_the_bar(model, plans):
    obj, scene = _transport_points(model, plans("FG+BT low"), "object")
    x0, x1, y0, y1 = scene.footprint
    under = (obj[:, 0] > x0) & (obj[:, 0] < x1) & (obj[:, 1] > y0) & (obj[:, 1] < y1)
    assert under.any()  # it does go under the deck ...
    assert np.all(obj[under, 2] < scene.bar_height)  # ... below the bar


def test_at_path_stays_above_the_bar(model, plans):
    obj, scene = _transport_points(model, plans("PG+AT high"), "object")
    x0, x1, y0, y1 = scene.footprint
    over = (obj[:, 0] > x0) & (obj[:, 0] < x1) & (obj[:, 1] > y0) & (obj[:, 1] < y1)
    assert over.any()  # it crosses the bridge ...
    half = SCENE.object_size[2] / 2
    assert np.all(obj[over, 2] - half > scene.bar_top)  # ... with the object's bottom above the bar


@pytest.mark.parametrize("name", ["FG+BT low", "PG+AT high", "FG high, no bar"])
def test_every_waypoint_is_within_the_joint_limits(model, plans, name):
    q = plans(name).trajectory.q
    assert np.all(q >= model.lower) and np.all(q <= model.upper)


@pytest.mark.parametrize("name", ["FG+BT low", "PG+AT high", "FG high, no bar"])
def test_dense_check_holds_along_every_phase(plans, name):
    result = plans(name)
    for phase, (path, c) in result.phases.items():
        for a, b in zip(path[:-1], path[1:]):
            assert c.valid(interpolate(a, b, 0.004)).all(), f"{phase} collides or leaves P_F5"


@pytest.mark.parametrize("name", ["FG+BT low", "PG+AT high"])
def test_trajectory_keeps_the_joint_speed_limits_and_the_act_order(model, plans, name):
    traj = plans(name).trajectory
    t = np.linspace(0, traj.duration, 4000)
    _, qd = sample(traj.times, traj.q, t)
    assert np.all(np.abs(qd) <= model.max_speed + 1e-9)
    assert [s[0] for s in traj.segments] == ["reach", "approach", "close", "lift", "transport", "lower", "open", "retreat"]
    assert 0 < traj.close_at < traj.open_at < traj.duration
    np.testing.assert_allclose(traj.q[0], robot.HOME)


def test_the_object_is_grasped_at_x1_and_placed_on_the_target(model, plans):
    result = plans("PG+AT high")
    _, c = result.phases["transport"]
    grasp_q = result.phases["lift"][0][0]
    place_q = result.phases["lower"][0][-1]
    for q, want in ((grasp_q, SCENE.object_start()), (place_q, SCENE.place_position("high"))):
        f = fk(model, q[None])[0, -1]
        np.testing.assert_allclose(f[:3, :3] @ c.held.center + f[:3, 3], want, atol=1e-3)


def test_an_unreachable_target_is_a_clear_failure(model, net):
    far = dataclasses.replace(SCENE, targets={**SCENE.targets, "high": dataclasses.replace(
        SCENE.targets["high"], position=(1.6, 0.0))})  # a perceived target the arm cannot reach
    result = plan_act(model, net, far, robot.HOME, "PG", "AT", "high")
    assert not result.ok
    assert result.reason == "target high is out of reach for PG"


def test_malformed_requests_raise():
    model, net = robot.default(), None
    with pytest.raises(PlannerInputError, match="grip"):
        plan_act(model, net, SCENE, robot.HOME, "XG", "AT", "high")
    with pytest.raises(PlannerInputError, match="goal"):
        plan_act(model, net, SCENE, robot.HOME, "PG", "AT", "middle")
    with pytest.raises(PlannerInputError, match="A2"):
        plan_act(model, net, SCENE, np.array([0, 1.0, 0, 0, 0, 0]), "PG", "AT", "high")
    with pytest.raises(PlannerInputError, match="workspace"):
        plan_act(model, net, scenario.default(), robot.HOME, "PG", "AT", "high")  # a scenario is not a plan input
