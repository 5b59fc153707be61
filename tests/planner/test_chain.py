"""planner.chain (issue 16): act k + 1 starts where act k ended, the objects not moved are obstacles."""

from dataclasses import replace

import numpy as np
import pytest

from planner import chain
from planner.collision import scene_from
from planner.constraint import Constraint
from planner.errors import PlannerInputError
from planner.workspace import ROBOT_MARGIN
from twin import layout
from twin import scenario as scn
from twin.robot import HOME

SIZE = (0.05, 0.05, 0.08)
OBJECTS = {"red": ((0.36, 0.0), SIZE), "blue": ((0.36, -0.13), SIZE)}
ACTS = [chain.ChainAct("red", "PG", "AT", "high"), chain.ChainAct("blue", "FG", "BT", "low")]


@pytest.fixture(scope="module")
def base():
    return layout.workspace_of(scn.default())


def test_the_act_workspace_has_the_other_objects_where_they_rest(base):
    ws0 = chain.act_workspace(base, OBJECTS, {}, "red")
    assert ws0.object_position == (0.36, 0.0)
    (blue,) = ws0.others
    assert blue.name == "object_blue" and np.allclose(blue.lower, (0.335, -0.155, 0.0))
    ws1 = chain.act_workspace(base, OBJECTS, {"red": "high"}, "blue")
    assert ws1.object_position == (0.36, -0.13)
    (red,) = ws1.others
    centre = np.add(red.lower, red.upper) / 2
    assert np.allclose(centre, base.place_position("high"))
    assert np.allclose(np.subtract(red.upper, red.lower), SIZE)  # full size: the margin kept on the reach
    (near,) = chain.act_workspace(base, OBJECTS, {"red": "high"}, "blue", leaving=True).others
    assert np.allclose(np.subtract(near.upper, near.lower), np.subtract(SIZE, 2 * ROBOT_MARGIN))
    # the planner's collision scene carries them
    assert "object_red" in scene_from(ws1).names


@pytest.mark.parametrize("args, what", [
    ((OBJECTS, {}, "green"), "moving: no green object"),
    ((OBJECTS, {"green": "high"}, "red"), "placed: no green object"),
    ((OBJECTS, {"blue": "middle"}, "red"), "placed.blue: no target 'middle'"),
])
def test_malformed_acts_are_named(base, args, what):
    with pytest.raises(PlannerInputError, match=what):
        chain.act_workspace(base, *args)


def test_a_chain_moving_an_object_twice_is_refused(model, net, base):
    with pytest.raises(PlannerInputError, match="moved twice"):
        chain.plan_chain(model, net, base, OBJECTS, [ACTS[0], ACTS[0]], HOME)
    with pytest.raises(PlannerInputError, match="at least one act"):
        chain.plan_chain(model, net, base, OBJECTS, [], HOME)


def test_the_second_act_starts_where_the_first_ended(model, net, base):
    r0, r1 = chain.plan_chain(model, net, base, OBJECTS, ACTS, HOME)
    assert r0.ok and r1.ok, (r0.reason, r1.reason)
    assert np.allclose(r0.trajectory.q[0], HOME)
    assert np.allclose(r1.trajectory.q[0], r0.trajectory.q[-1])
    assert not np.allclose(r1.trajectory.q[0], HOME)


def test_a_failing_act_is_named(model, net, base):
    # PG + BT to the low target is the act the bridge forbids (planner/test_act.py); here as act 1
    bad = [ACTS[0], chain.ChainAct("blue", "PG", "BT", "low")]
    results = chain.plan_chain(model, net, base, OBJECTS, bad, HOME)
    assert len(results) == 2 and results[0].ok and not results[1].ok
    assert results[1].reason.startswith("act 1 (blue PG+BT to low): ")


def test_act_1_departs_from_the_released_object_and_keeps_every_margin(model, net, base):
    """sequence-order's layout (the objects' positions swapped: red at y + 0.07, blue at y - 0.07): on the
    stack act 1's thumb touched the placed red object 0.04 s in, its reach planned from a start within the
    margin of red. Now act 1 departs straight up, then every later posture of it keeps the full margin."""
    from planner.constraint import paths_valid
    from planner.kinematics import fk

    x, y = scn.default().object.position
    # red 4 mm wider than the grasp frames' tuning: after PG the open thumb hangs beside its near face,
    # within the margin (with the 5 cm object the retreat ends just clear of it)
    swapped = {"red": ((x, y + 0.07), (0.054, 0.054, 0.08)), "blue": ((x, y - 0.07), SIZE)}
    r0, r1 = chain.plan_chain(model, net, base, swapped, ACTS, HOME)
    assert r0.ok and r1.ok, (r0.reason, r1.reason)
    full = chain.act_workspace(base, swapped, {"red": "high"}, "blue")
    c_full = Constraint(model, scene_from(full, object_at="start"), "open", None)
    end0 = r0.trajectory.q[-1]
    assert not c_full.valid(end0[None])[0]  # act 0 ends within red's margin: a depart is needed
    leave = r1.phases["depart"].path
    assert np.allclose(leave[0], end0) and np.allclose(r1.trajectory.q[0], end0)
    up = fk(model, leave)[:, -1, :3, 3]
    assert np.all(np.diff(up[:, 2]) > 0) and np.allclose(up[:, :2], up[0, :2], atol=2e-3)  # straight up
    assert 0 < r1.telemetry["depart_m"] <= chain.DEPART_MAX_M
    assert c_full.valid(leave[-1:])[0] and paths_valid(c_full, r1.phases["reach"].path[None])[0]
    first, last = r1.trajectory.segments[0], r1.trajectory.segments[1]
    assert first.name == "depart" and last.name == "reach" and first.last == last.first
    assert r1.trajectory.close_at > r1.trajectory.times[first.last]  # the hand closes after the depart
    assert np.all(np.diff(r1.trajectory.times) > 0)


def test_a_start_no_depart_clears_is_refused_saying_so(model, base):
    ws = chain.act_workspace(base, OBJECTS, {"red": "high"}, "blue")
    walled = replace(ws, others=ws.others + (_slab(),))
    leave, why = chain.depart(model, walled, ws, HOME)
    assert leave is None and why.startswith(f"no depart up to {chain.DEPART_MAX_M} m from the start: still ")


def _slab():
    """A box over the whole workspace from the table up to 2 m: nothing inside it ever clears."""
    return chain.Box("slab", "object", (-2.0, -2.0, 0.0), (2.0, 2.0, 2.0))
