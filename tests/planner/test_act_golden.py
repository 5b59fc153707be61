"""The whole act is planned as before the planner was made faster (issue 15: the act cold in 300 ms).

Golden plans (tests/planner/act_golden.py): the default scene and campaign worlds, perceived margins,
PG + AT to high, FG + BT to low and FG + AT to high (no place posture: its reason). Every case must give
the same success and reason, the same phases (waypoint indices) and the same waypoints and times within
1e-6 rad / s (floating-point reordering only), and planning twice gives bit-identical trajectories
(determinism). data/act_golden.npz is recorded with the closed-form goal sets (planner.ik.closed_form);
data/act_golden_iterative.npz holds the plans of the iterative goal sets before it (main 48b8f92's
act_golden.npz): every act must keep that success and reason and grasp at the same flange pose.
"""

import numpy as np
import pytest

from planner.act import plan_act
from planner.robot import HOME
from services.bench.planner import act_cases

from planner.kinematics import fk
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



def test_closed_form_goal_sets_keep_every_outcome_and_grasp_of_the_iterative_ones(model, planned):
    """The plans before the closed-form IK: same success and reason, and the grasp (the end of the
    approach) at the same flange pose within the iterative solver's tolerances (0.2 mm, 0.01 rad). A
    failure fails at the same stage; the body it names is the most frequent rejection over the goal
    set, which the exact set may tip to a neighbour (world 0's FG + AT: "wrist" for "forearm hits bar")."""
    with np.load(PATH.with_name("act_golden_iterative.npz")) as data:
        old = {k: data[k] for k in data.files}
    for name, r in planned.items():
        assert bool(old[f"{name}/ok"]) == r.ok, name
        assert str(old[f"{name}/reason"]).split(":")[0] == r.reason.split(":")[0], name
        if r.ok:
            grasp_old = old[f"{name}/q"][old[f"{name}/segments"][1][1]]
            grasp_new = r.trajectory.q[r.trajectory.segments[1].last]
            a, b = fk(model, np.array([grasp_old, grasp_new]))[:, -1]
            assert np.linalg.norm(a[:3, 3] - b[:3, 3]) < 4e-4, name
            assert np.arccos(np.clip((np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2, -1, 1)) < 0.02, name
