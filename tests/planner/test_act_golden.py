"""The whole act is planned as before the planner was made faster (issue 15: the act cold in 300 ms).

Golden plans (tests/planner/act_golden.py, recorded before the speed-up on main b75cbc2): the default
scene and campaign worlds, perceived margins, PG + AT to high, FG + BT to low and FG + AT to high (no
place posture: its reason). Every case must give the same success and reason, the same phases (waypoint
indices) and the same waypoints and times within 1e-6 rad / s (floating-point reordering only), and
planning twice gives bit-identical trajectories (determinism).
"""

import numpy as np
import pytest

from planner.act import plan_act
from planner.robot import HOME
from services.bench.planner import act_cases

from tests.planner.act_golden import PATH, WORLDS

CASES = {name: (ws, g, p, goal) for name, ws, g, p, goal in act_cases(WORLDS, failing=True)}


@pytest.fixture(scope="module")
def golden():
    with np.load(PATH) as data:
        return {k: data[k] for k in data.files}


@pytest.fixture(scope="module")
def planned(model, net):
    return {name: plan_act(model, net, ws, HOME, g, p, goal) for name, (ws, g, p, goal) in CASES.items()}


@pytest.mark.parametrize("name", sorted(CASES))
def test_the_act_is_planned_as_before(golden, planned, name):
    r = planned[name]
    assert bool(golden[f"{name}/ok"]) == r.ok
    assert str(golden[f"{name}/reason"]) == r.reason
    if r.ok:
        assert np.array_equal(golden[f"{name}/segments"], [(s.first, s.last) for s in r.trajectory.segments])
        np.testing.assert_allclose(r.trajectory.q, golden[f"{name}/q"], rtol=0, atol=1e-6)
        np.testing.assert_allclose(r.trajectory.times, golden[f"{name}/times"], rtol=0, atol=1e-6)


def test_the_golden_cases_cover_both_acts_and_a_failure(golden):
    oks = {name: bool(golden[f"{name}/ok"]) for name in CASES}
    assert sum(oks.values()) == 2 * (WORLDS + 1) and not all(oks.values())
    assert all("no collision-free place posture for FG at target high" in str(golden[f"{n}/reason"])
               for n, ok in oks.items() if not ok)


def test_planning_the_same_act_twice_gives_the_same_trajectory(model, net, planned):
    name = "world0 FG+BT->low"
    ws, g, p, goal = CASES[name]
    again = plan_act(model, net, ws, HOME, g, p, goal)
    assert again.ok and np.array_equal(again.trajectory.q, planned[name].trajectory.q)
    assert np.array_equal(again.trajectory.times, planned[name].trajectory.times)
