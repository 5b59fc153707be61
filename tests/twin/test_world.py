"""The workspace scene: built from the layout boxes, a removable bar, a resting object, refusals."""

import numpy as np
import pytest
import sapien

from twin import layout
from twin import scenario as S
from twin.world import PARK, World, marker_boxes


@pytest.fixture(scope="module")
def world():
    return World(S.default())


def entity_named(scene, name):
    found = [e for e in scene.get_entities() if e.name == name]
    assert len(found) == 1, f"{name}: {len(found)} entities"
    return found[0]


def test_every_layout_box_is_a_body_at_its_place(world):
    sc = world.scenario
    for box in [*layout.obstacles(sc, bar=True), layout.object_box(sc)]:
        e = entity_named(world.scene, box.name)
        np.testing.assert_allclose(e.get_pose().p, box.center, atol=1e-6, err_msg=box.name)
        body = e.find_component_by_type(sapien.physx.PhysxRigidBaseComponent)
        (shape,) = body.get_collision_shapes()
        np.testing.assert_allclose(shape.half_size, box.half_size, atol=1e-6, err_msg=box.name)


def test_the_object_has_the_scenarios_colour_and_a_wooden_mass():
    sc = S.from_dict({"object": {"color": "blue"}})
    w = World(sc)
    render = w.object.find_component_by_type(sapien.render.RenderBodyComponent)
    np.testing.assert_allclose(render.render_shapes[0].material.base_color[:3], S.COLORS["blue"], atol=1e-6)
    assert 0.05 < w.object_body.mass < 0.2  # 0.05 x 0.05 x 0.08 m of wood


def test_the_object_rests_at_its_start_under_physics(world):
    world.reset()
    world.step(250)  # 0.5 s
    np.testing.assert_allclose(world.object_position(), layout.object_start(world.scenario), atol=1e-3)


def test_the_bar_can_be_removed_and_put_back(world):
    bar_center = next(b for b in layout.bridge(world.scenario) if b.kind == "bar").center
    world.set_bar(False)
    assert not world.bar_present and np.allclose(world.bar.get_pose().p, PARK.p)
    world.set_bar(True)
    np.testing.assert_allclose(world.bar.get_pose().p, bar_center, atol=1e-6)


def test_reset_gives_the_robot_its_bridge():
    w = World(S.from_dict({"bridge": {"bar": False}}))
    w.set_bar(True)
    w.reset()
    assert not w.bar_present


def test_markers_sit_on_the_pillar_fronts_and_target_tops_clear_of_a_placed_object():
    sc = S.default()
    markers = {m.name: m for m in marker_boxes(sc)}
    assert set(markers) == {"marker_pillar_left", "marker_pillar_right", "marker_target_high", "marker_target_low"}
    for pillar in layout.bridge(sc, bar=False):
        m = markers[f"marker_{pillar.name}"]
        assert m.upper[0] == pytest.approx(pillar.lower[0])  # on the face towards the robot and cameras
    for goal in ("high", "low"):
        m, obj = markers[f"marker_target_{goal}"], layout.object_box(sc, at=goal)
        assert m.lower[2] == pytest.approx(layout.surface_height(sc, goal))
        assert np.any(m.upper < obj.lower) or np.any(m.lower > obj.upper)  # not covered


@pytest.mark.parametrize("goal", ["high", "low"])
def test_placed_at_names_the_target_the_object_rests_on(world, goal):
    sc = world.scenario
    world.object.set_pose(sapien.Pose(layout.place_position(sc, goal)))
    assert world.placed_at() == goal
    world.object.set_pose(sapien.Pose(layout.place_position(sc, goal) + [0, 0, 0.05]))
    assert world.placed_at() is None  # held above it
    world.reset()
    assert world.placed_at() is None


@pytest.mark.parametrize("data, key", [
    ({"object": {"size": [0.5, 0.05, 0.08]}}, "object.size"),
    ({"bridge": {"bar_height": 0.05}}, "bridge.bar_height"),
    ({"targets": {"high": {"height": 0.0}}}, "targets.high.height"),
], ids=["huge-object", "bar-too-low", "high-not-high"])
def test_a_broken_scenario_is_refused_naming_the_key(data, key):
    with pytest.raises(S.ScenarioError, match=key.replace(".", r"\.")):
        World(S.from_dict(data))


def test_a_hand_built_broken_scenario_is_refused_before_a_scene_exists():
    with pytest.raises(S.ScenarioError, match=r"object\.size"):
        World(S.Scenario(object=S.ObjectSpec(size=(0.5, 0.05, 0.08))))
