"""The benchmark's OMPL adapters answer with the planner's own checker (no timing assertions here)."""

import numpy as np
import pytest

from planner.collision import scene_from
from planner.constraint import Constraint
from planner.robot import HOME
from services.bench import planner as bench_planner
from twin import layout, scenario

pytest.importorskip("ompl")
DEG = np.pi / 180


@pytest.fixture(scope="module")
def free(model):
    return Constraint(model, scene_from(layout.workspace_of(scenario.default()), object_at=None), "open", None)


def test_rrtconnect_and_prm_solve_an_open_query(free):
    goal = np.array([[40, -60, 100, 0, 40, 0]]) * DEG
    ok, ms, length = bench_planner._rrtconnect(free, HOME[None], goal, timeout=5.0)
    assert ok and ms > 0 and length >= np.linalg.norm(goal[0] - HOME) - 1e-9
    ok, ms, length = bench_planner._prm(free, HOME[None], goal, timeout=5.0)
    assert ok and length >= np.linalg.norm(goal[0] - HOME) - 1e-9


def test_scenes_are_valid_seeded_and_varied():
    a, b = bench_planner.scenes(6), bench_planner.scenes(6)
    assert [s.object.position for s in a] == [s.object.position for s in b]
    assert len({s.bridge.bar_height for s in a}) == 6
    for s in a:
        assert scenario.validate(s) is s
