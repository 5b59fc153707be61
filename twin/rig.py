"""A minimal physics rig from the scene description: table, bridge, targets and the object, no cameras.

For the robot's tests and the physics benchmark, which need the physical bodies only. The full
workspace (lights, occluder, demonstrator, cameras, colours) is twin/world.py; both build their static
boxes from `twin.layout`, so geometry and entity names agree: each body is named after its layout box
("table", "pillar_left", "pillar_right", "bar", "target_high", "target_low", "object").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sapien

from twin import layout, physics
from twin.robot import Robot, build_robot
from twin.scenario import Scenario

OBJECT_DENSITY = 700.0  # kg/m^3, wood (as twin/world.py): the default 0.05 x 0.05 x 0.08 m box weighs 0.14 kg


@dataclass
class Rig:
    scene: sapien.Scene
    robot: Robot
    object: sapien.Entity
    obstacles: dict[str, sapien.Entity]  # layout name -> static entity
    scenario: Scenario


def static_box(scene: sapien.Scene, box: layout.Box, mat: sapien.physx.PhysxMaterial) -> sapien.Entity:
    builder = scene.create_actor_builder()
    builder.add_box_collision(half_size=box.half_size, material=mat)
    entity = builder.build_static(name=box.name)
    entity.set_pose(sapien.Pose(p=box.center))
    return entity


def object_body(scene: sapien.Scene, scenario: Scenario, cfg: physics.PhysicsConfig) -> sapien.Entity:
    box = layout.object_box(scenario)
    builder = scene.create_actor_builder()
    builder.add_box_collision(half_size=box.half_size, material=physics.material(cfg.object), density=OBJECT_DENSITY)
    entity = builder.build(name="object")
    entity.set_pose(sapien.Pose(p=box.center))
    return entity


def build_rig(scenario: Scenario, cfg: physics.PhysicsConfig = physics.PhysicsConfig(), bar: bool | None = None) -> Rig:
    """Scene with the robot at HOME, open hand, the object at its start pose, and the fixed boxes."""
    scene = physics.create_scene(cfg)
    mat = physics.material(cfg.furniture)
    obstacles = {b.name: static_box(scene, b, mat) for b in layout.obstacles(scenario, bar)}
    obj = object_body(scene, scenario, cfg)
    robot = build_robot(scene, cfg=cfg)
    return Rig(scene, robot, obj, obstacles, scenario)


def place_object(rig: Rig, center, quat=(1.0, 0.0, 0.0, 0.0)) -> None:
    """Put the object at rest at `center` (m, world) between trials."""
    rig.object.set_pose(sapien.Pose(p=np.asarray(center, float), q=np.asarray(quat, float)))
    body = rig.object.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
    body.set_linear_velocity(np.zeros(3))
    body.set_angular_velocity(np.zeros(3))
