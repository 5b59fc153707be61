"""One motion on the posture network: validity, lazy edge checks, refinement, failures with reasons."""

import numpy as np
import pytest

from planner import network
from planner.collision import scene_from
from planner.constraint import Constraint, interpolate, motion_valid
from planner.errors import PlannerInputError
from planner.robot import HOME
from planner.search import Budget, connect
from twin import layout, scenario

DEG = np.pi / 180
LEFT = np.array([60, -60, 100, 0, 40, 0]) * DEG
RIGHT = np.array([-60, -60, 100, 0, 40, 0]) * DEG


@pytest.fixture(scope="module")
def free(model):
    return Constraint(model, scene_from(layout.workspace_of(scenario.default()), object_at=None), "open", None)


def test_path_joins_start_and_a_goal_and_is_densely_valid(model, net, free):
    m = connect(net, free, HOME, np.array([LEFT, RIGHT]))
    assert m.ok, m.reason
    np.testing.assert_allclose(m.path[0], HOME)
    assert m.goal_index in (0, 1)
    np.testing.assert_allclose(m.path[-1], [LEFT, RIGHT][m.goal_index])
    for a, b in zip(m.path[:-1], m.path[1:]):
        assert free.valid(interpolate(a, b, 0.004)).all()
    assert m.telemetry["wavefront_reach"] > 0 and m.telemetry["network_size"] == net.size


def _blocked_pair(model, c):
    """Two valid postures whose straight joint segment is not valid (deterministic)."""
    nodes = network.build(model, network.NetworkParams(nodes=400, k=8, seed=7)).nodes
    nodes = nodes[c.valid(nodes)]
    for a, b in zip(nodes[0::2], nodes[1::2]):
        if not motion_valid(c, a, b):
            return a, b
    raise AssertionError("no blocked pair")


def test_refinement_adds_nodes_when_the_sparse_network_has_no_path(model, free):
    a, b = _blocked_pair(model, free)
    sparse = network.build(model, network.NetworkParams(nodes=12, k=2, seed=1))
    m = connect(sparse, free, a, b[None], Budget(rounds=10, per_round=200))
    assert m.ok, m.reason
    assert m.telemetry["rounds"] >= 1 and m.telemetry["network_size"] > 12
    assert sparse.size == 12  # the caller's network is untouched unless learn=True
    for p, q in zip(m.path[:-1], m.path[1:]):
        assert free.valid(interpolate(p, q, 0.004)).all()


def test_an_exhausted_budget_is_a_failure_with_a_reason(model, free):
    a, b = _blocked_pair(model, free)
    sparse = network.build(model, network.NetworkParams(nodes=12, k=2, seed=1))
    m = connect(sparse, free, a, b[None], Budget(rounds=0))
    assert not m.ok and "refinement budget" in m.reason


def test_invalid_start_or_goals_fail_with_a_reason(model, net, free):
    through_table = np.array([0, 30, 60, 0, 60, 0]) * DEG  # the hand is below the table top
    assert not free.valid(through_table)[0]
    m = connect(net, free, through_table, LEFT[None])
    assert not m.ok and m.reason.startswith("the start posture is not valid: ")
    m = connect(net, free, HOME, through_table[None])
    assert not m.ok and m.reason.startswith("no goal posture is valid")
    assert not connect(net, free, HOME, np.empty((0, 6))).ok


def test_bad_shapes_raise(net, free):
    with pytest.raises(PlannerInputError, match="goals"):
        connect(net, free, HOME, np.zeros((2, 5)))
