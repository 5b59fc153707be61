"""The planner's own workspace: built from a perceived scene, grown by the perception margin, no twin.

planner/ plans on planner.workspace.Workspace only (issue 11): these pin down its boxes against the
twin's bodies (the same world when the estimate is exact), the margin, the boundary checks, and that
no module of planner/ imports twin/ (so nothing of a scenario can reach the planner by import).
"""

import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from planner import geometry, workspace
from planner.collision import ROBOT_MARGIN, scene_from
from planner.errors import PlannerInputError
from twin import layout
from twin.scenario import default

ROOT = Path(__file__).resolve().parents[2]


def test_no_planner_module_imports_twin():
    bad = []
    for path in sorted((ROOT / "planner").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            bad += [f"{path.name}: {n}" for n in names if n == "twin" or n.startswith(("twin.", "services"))]
    assert bad == []


def test_the_exact_workspace_is_the_twins_world():
    """Margin 0 and the truth: the planner's boxes are the twin's bodies, the table included."""
    s = default()
    scene = scene_from(layout.workspace_of(s), object_at=None)
    for box in layout.obstacles(s):
        i = scene.names.index(box.name)
        np.testing.assert_allclose(scene.lo[i], box.lower, atol=1e-12)
        np.testing.assert_allclose(scene.hi[i], box.upper, atol=1e-12)
    assert len(scene.names) == len(layout.obstacles(s))


def test_the_margins_grow_each_face_by_its_own_error_but_not_the_target_surfaces():
    m = workspace.Margins(deck_x=0.001, bar_z=0.002, pillar_y=0.003, target_xy=0.004)
    exact = scene_from(layout.workspace_of(s := default()), object_at=None)
    grown = scene_from(layout.workspace_of(s, margins=m), object_at=None)
    for name in ("pillar_left", "bar"):
        i = exact.names.index(name)
        np.testing.assert_allclose(grown.lo[i], exact.lo[i] - [0.001, 0.003, 0.002])
        np.testing.assert_allclose(grown.hi[i], exact.hi[i] + [0.001, 0.003, 0.002])
    i = exact.names.index("target_low")
    np.testing.assert_allclose(grown.lo[i][:2], exact.lo[i][:2] - 0.004)
    assert grown.hi[i][2] == exact.hi[i][2]  # the object is put down on it: not raised
    j = exact.names.index("table")
    np.testing.assert_allclose(grown.hi[j], exact.hi[j])  # the cell's table is not perceived
    assert grown.bar_height == pytest.approx(exact.bar_height - 0.002)  # BT keeps under the grown bar
    assert grown.footprint[0] == pytest.approx(exact.footprint[0] - 0.001)


def test_the_perception_margins_follow_the_measured_errors():
    """The figures of services/bench/scene_error.py (24 worlds) and campaign worlds 0-29 (the marker
    fit), combined with the robot's margin."""
    from planner.collision import ROBOT_MARGIN

    assert workspace.ROBOT_MARGIN == ROBOT_MARGIN
    worst_mm = {"deck_x": 1.07, "bar_z": 1.65, "pillar_y": 2.28, "target_xy": 4.3}
    for name, err in worst_mm.items():
        assert 1e3 * workspace.SCENE_ERRORS[name] >= err
        clearance = ROBOT_MARGIN + getattr(workspace.PERCEPTION_MARGINS, name)
        assert clearance == pytest.approx(np.hypot(ROBOT_MARGIN, workspace.SCENE_ERRORS[name]))
    assert workspace.beyond_robot_margin(0.0) == 0.0


def test_place_points_stay_on_the_footprint_centre_first():
    ws = layout.workspace_of(default(), margins=workspace.Margins(target_xy=0.007))  # 1.8 cm of slack
    pts = ws.place_positions("high")
    np.testing.assert_allclose(pts[0], ws.place_position("high"))
    t = ws.targets["high"]
    for p in pts:  # the object wholly on the target, the margin kept
        assert np.all(np.abs(p[:2] - t.position) + 0.025 <= np.asarray(t.size) / 2 - 0.007 + 1e-9)
    assert len(pts) == 9 and len({tuple(np.round(p, 6)) for p in pts}) == 9  # centre, 4 sides, 4 corners


def test_the_object_at_its_start_and_on_a_target():
    ws = layout.workspace_of(default())
    np.testing.assert_allclose(ws.object_start(), layout.object_start(default()))
    np.testing.assert_allclose(ws.place_position("high"), layout.place_position(default(), "high"))
    box = scene_from(ws, object_at="low")
    i = box.names.index("object")
    assert box.lo[i][2] == pytest.approx(layout.surface_height(default(), "low") + ROBOT_MARGIN)


@pytest.mark.parametrize("change, match", [
    (lambda w: dataclasses.replace(w, object_size=(0.05, 0.0, 0.08)), "object_size"),
    (lambda w: dataclasses.replace(w, object_position=(np.nan, 0.0)), "object_position"),
    (lambda w: dataclasses.replace(w, bridge=dataclasses.replace(w.bridge, deck=(0.6, 0.5))), "deck"),
    (lambda w: dataclasses.replace(w, bridge=dataclasses.replace(w.bridge, pillars={})), "pillars"),
    (lambda w: dataclasses.replace(w, bridge=dataclasses.replace(w.bridge, bar_top=0.1)), "bar_height"),
    (lambda w: workspace.Margins(bar_z=0.2), "bar_z"),
], ids=["flat object", "nan position", "deck backwards", "no pillars", "bar top under its underside", "margin"])
def test_a_malformed_workspace_is_refused_naming_what(change, match):
    with pytest.raises(PlannerInputError, match=match):
        change(layout.workspace_of(default()))


def test_capsule_against_oriented_box_hand_computed():
    rot45 = np.array([[np.cos(np.pi / 4), -np.sin(np.pi / 4), 0], [np.sin(np.pi / 4), np.cos(np.pi / 4), 0], [0, 0, 1]])
    c = np.zeros((3, 3))
    rot = np.stack([np.eye(3), rot45, rot45])
    half = np.array([0.1, 0.1, 0.1])
    # a vertical segment at x = 0.15: 0.05 from the face of the unrotated cube, 0.15 - 0.1414 from the
    # rotated cube's edge; at x = 0.25 it clears the rotated cube's edge (0.1414) by more than 0.06
    p0 = np.array([[0.15, 0.0, -1.0], [0.15, 0.0, -1.0], [0.25, 0.0, -1.0]])
    p1 = p0 + [0.0, 0.0, 2.0]
    assert geometry.capsules_hit_obbs(p0, p1, 0.06, c, rot, half).tolist() == [True, True, False]
    assert geometry.capsules_hit_obbs(p0, p1, 0.04, c, rot, half).tolist() == [False, True, False]


def test_the_table_is_defined_once():
    assert layout.TABLE_EXTENT is workspace.TABLE_EXTENT and layout.TABLE_THICKNESS == workspace.TABLE_THICKNESS


def test_a_pad_seen_below_the_table_is_on_the_table():
    """Stereo error can put a 4 mm pad's surface a few mm under z = 0 (campaign seed 1 worlds 19 and 52:
    4.2 mm low). The table is known: the object is put down on the table top there, and no inverted box
    (top under its bottom) is left for the held object to 'hit' at every place posture."""
    from dataclasses import replace

    from planner.collision import scene_from

    ws = layout.workspace_of(default())
    low = ws.targets["low"]
    sunk = replace(ws, targets={**ws.targets, "low": replace(low, height=-0.0002)})
    assert sunk.place_position("low")[2] == pytest.approx(ws.object_size[2] / 2)
    scene = scene_from(sunk, object_at=None)
    assert "target_low" not in scene.names and np.all(scene.hi >= scene.lo)
    assert "target_low" in scene_from(ws, object_at=None).names  # a pad seen above the table stays one
