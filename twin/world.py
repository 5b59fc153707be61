"""The bridge-paradigm workspace as a SAPIEN scene, built from the scenario's layout boxes.

Every static body comes from `twin.layout` (the one scene description the planner shares): table,
pillars, the removable bar, the two targets. On top of those: the dynamic objects in their colours
(`objects`, colour -> entity; `object` is act 0's, the scenario's `object`; issue 16), small yellow marker patches (pillar fronts and target tops, for vision), an occluder screen
(visual only, parked out of sight until the demonstrator shows it) and the lights.

Errors (the twin's exception tree): `WorldError` (RuntimeError) for a world that cannot be built or
driven; `twin.demonstrator.DemonstrationError` and `twin.cameras.CameraError` derive from it.
`twin.scenario.ScenarioError` (ValueError) is raised before anything is built for a broken scenario.
"""

from __future__ import annotations

import numpy as np
import sapien

from twin import layout, physics
from twin.scenario import COLORS, MARKER, Scenario, validate

# Neutral greys for everything that vision does not segment (no hue near the palette in twin.scenario).
TABLE_RGB = (0.42, 0.42, 0.40)
PILLAR_RGB = (0.30, 0.30, 0.32)
BAR_RGB = (0.55, 0.55, 0.57)
TARGET_RGB = {"high": (0.80, 0.80, 0.80), "low": (0.92, 0.92, 0.92)}
OCCLUDER_RGB = (0.18, 0.18, 0.18)
OBJECT_DENSITY = 500.0  # kg/m^3, wood: the default 0.05 x 0.05 x 0.08 m box weighs 0.1 kg (as twin.rig)
MARKER_SIZE = 0.02  # side of a square marker patch (m)
MARKER_THICKNESS = 0.001
PARK = sapien.Pose([0.0, 0.0, -2.0])  # under the table, out of every camera's view and every contact


class WorldError(RuntimeError):
    """A world that cannot be built or driven (the root of the twin's runtime errors)."""


def new_scene(cfg: physics.PhysicsConfig = physics.PhysicsConfig()) -> sapien.Scene:
    """A scene with the project's physics settings (twin.physics: dt, solver, contact offsets)."""
    return physics.create_scene(cfg)


def _material(cfg: physics.PhysicsConfig, kind: str) -> sapien.physx.PhysxMaterial:
    return physics.material(cfg.object if kind == "object" else cfg.furniture)


def _render_material(rgb) -> sapien.render.RenderMaterial:
    return sapien.render.RenderMaterial(base_color=[*rgb, 1.0], roughness=0.8, metallic=0.0)


def _add_box(scene, cfg, box: layout.Box, rgb, *, kind: str, collision: bool = True):
    builder = scene.create_actor_builder()
    builder.add_box_visual(half_size=box.half_size, material=_render_material(rgb))
    if collision:
        builder.add_box_collision(half_size=box.half_size, material=_material(cfg, kind))
    builder.set_initial_pose(sapien.Pose(box.center))
    return builder


def marker_boxes(scenario: Scenario) -> list[layout.Box]:
    """Yellow marker patches: one on the front (-x) face of each pillar near its top, one on each target.

    Target markers sit at a left corner of the top surface, where a placed object leaves them visible:
    the low target's at the front, facing the robot-side cameras through the bridge opening; the high
    target's at the back, above the line of sight over the deck.
    """
    h, t = MARKER_SIZE / 2, MARKER_THICKNESS / 2
    boxes = []
    for pillar in layout.bridge(scenario, bar=False):
        lo, hi = pillar.lower, pillar.upper
        cy, cz = (lo[1] + hi[1]) / 2, hi[2] - 0.03
        boxes.append(layout.Box(f"marker_{pillar.name}", "marker", (lo[0] - t, cy, cz), (t, h, h)))
    for target in layout.targets(scenario):
        lo, hi = target.lower, target.upper
        # the high target's front edge is under the cameras' line of sight over the deck: its marker sits
        # at the back-left corner instead (services/vision/scene.py reads it from there)
        x = hi[0] - h - 0.004 if target.name == "target_high" else lo[0] + h + 0.004
        boxes.append(layout.Box(f"marker_{target.name}", "marker", (x, hi[1] - h - 0.004, hi[2] + t), (h, h, t)))
    return boxes


class World:
    """One staged scenario in one SAPIEN scene; the robot side adds its articulation to `scene`.

    `object` is the dynamic object act 0 moves (entity), `object_body` its PhysX rigid-dynamic component;
    `objects` / `bodies` hold every object by colour (the primary one named "object", the others
    "object_<colour>").
    """

    def __init__(self, scenario: Scenario, scene: sapien.Scene | None = None,
                 cfg: physics.PhysicsConfig = physics.PhysicsConfig()):
        self.scenario, self.cfg = validate(scenario), cfg
        try:
            self.scene = new_scene(cfg) if scene is None else scene
        except RuntimeError as exc:
            raise WorldError(f"cannot create the SAPIEN scene (needs a Vulkan device): {exc}") from exc
        self.statics: dict[str, sapien.Entity] = {}
        self._build()
        self.reset()

    # -------------------------------------------------------------- building
    def _build(self) -> None:
        s, scene = self.scenario, self.scene
        k = s.render.brightness  # [render] brightness scales every light
        scene.set_ambient_light([0.45 * k] * 3)
        scene.add_directional_light([0.4, 0.3, -1.0], [0.9 * k] * 3)
        scene.add_directional_light([-0.5, -0.4, -0.6], [0.3 * k] * 3)
        self.statics["table"] = _add_box(scene, self.cfg, layout.table(s), TABLE_RGB, kind="table").build_static("table")
        for pillar in layout.bridge(s, bar=False):
            self.statics[pillar.name] = _add_box(scene, self.cfg, pillar, PILLAR_RGB, kind="bridge").build_static(pillar.name)
        for target in layout.targets(s):
            rgb = TARGET_RGB[target.name.removeprefix("target_")]
            self.statics[target.name] = _add_box(scene, self.cfg, target, rgb, kind="target").build_static(target.name)
        for marker in marker_boxes(s):
            builder = _add_box(scene, self.cfg, marker, MARKER, kind="marker", collision=False)
            self.statics[marker.name] = builder.build_static(marker.name)
        # The bar is kinematic so it can be removed (parked) and put back between demonstration and
        # execution: the human and the robot may see different bridges.
        bar_box = next(b for b in layout.bridge(s, bar=True) if b.kind == "bar")
        self._bar_pose = sapien.Pose(bar_box.center)
        self.bar = _add_box(scene, self.cfg, bar_box, BAR_RGB, kind="bridge").build_kinematic("bar")
        self.objects: dict[str, sapien.Entity] = {}
        self.bodies: dict[str, sapien.physx.PhysxRigidDynamicComponent] = {}
        for i, spec in enumerate(s.objects):
            obj = layout.object_box(self.view(spec.color))
            builder = scene.create_actor_builder()
            builder.add_box_visual(half_size=obj.half_size, material=_render_material(COLORS[spec.color]))
            builder.add_box_collision(half_size=obj.half_size, material=_material(self.cfg, "object"),
                                      density=OBJECT_DENSITY)
            entity = builder.build("object" if i == 0 else f"object_{spec.color}")
            self.objects[spec.color] = entity
            self.bodies[spec.color] = entity.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
        self.object, self.object_body = self.objects[s.object.color], self.bodies[s.object.color]
        self.occluder = self._build_occluder()

    def _build_occluder(self) -> sapien.Entity:
        # A screen 0.8 x 0.6 m, visual only (it hides things from the cameras, never touches anything).
        builder = self.scene.create_actor_builder()
        builder.add_box_visual(half_size=[0.005, 0.40, 0.30], material=_render_material(OCCLUDER_RGB))
        entity = builder.build_kinematic("occluder")
        entity.set_pose(PARK)
        return entity

    # -------------------------------------------------------------- driving
    @property
    def dt(self) -> float:
        return self.scene.get_timestep()

    def view(self, color: str) -> Scenario:
        """The scenario as the object of colour `color` sees it: that object alone (layout's one-object view)."""
        from dataclasses import replace

        return replace(self.scenario, object=self.scenario.object_of(color), others=(), acts=())

    def reset(self) -> None:
        """Every object at its start pose at rest, bar as `bridge.bar` says (the robot's view), occluder away."""
        self.set_bar(self.scenario.bridge.bar)
        self.hide_occluder()
        for color, entity in self.objects.items():
            self.release(color)
            entity.set_pose(sapien.Pose(layout.object_start(self.view(color))))
            self.bodies[color].set_linear_velocity([0.0, 0.0, 0.0])
            self.bodies[color].set_angular_velocity([0.0, 0.0, 0.0])

    def set_bar(self, present: bool) -> None:
        self.bar.set_pose(self._bar_pose if present else PARK)
        self.bar_present = bool(present)

    def show_occluder(self, pose: sapien.Pose) -> None:
        """Put the screen at `pose` (its thin axis is the pose's x axis: point it at the cameras)."""
        self.occluder.set_pose(pose)
        self.occluder_shown = True

    def hide_occluder(self) -> None:
        self.occluder.set_pose(PARK)
        self.occluder_shown = False

    def hold_object(self, pose: sapien.Pose) -> None:
        """Carry the object kinematically (the demonstrator's hand holds it) at `pose`."""
        self.hold(self.scenario.object.color, pose)

    def release_object(self) -> None:
        """Let the object go: dynamic again, at rest, so physics settles it where it was put."""
        self.release(self.scenario.object.color)

    def hold(self, color: str, pose: sapien.Pose) -> None:
        """Carry the object of colour `color` kinematically at `pose` (KeyError names a missing colour)."""
        body = self.bodies[color]
        if not body.kinematic:
            body.set_kinematic(True)
        body.set_kinematic_target(pose)
        self.objects[color].set_pose(pose)

    def release(self, color: str) -> None:
        """Let the object of colour `color` go: dynamic again, at rest."""
        body = self.bodies[color]
        if body.kinematic:
            body.set_kinematic(False)
            body.set_linear_velocity([0.0, 0.0, 0.0])
            body.set_angular_velocity([0.0, 0.0, 0.0])

    def object_position(self) -> np.ndarray:
        return np.asarray(self.object.get_pose().p, dtype=float)

    def placed_at(self, tolerance: float = 0.01, color: str | None = None) -> str | None:
        """The target the object (of colour `color`, default act 0's) rests on now (twin.execution's rule,
        the outcome's), or None."""
        from twin.execution import target_at  # noqa: PLC0415 - the robot side's module, one rule for both

        color = color or self.scenario.object.color
        return target_at(self.scenario, self.objects[color].get_pose(), tolerance,
                         size=self.scenario.object_of(color).size)

    def rests(self) -> dict:
        """Where every object is now: colour -> twin.execution.Rest (target, centre, upright)."""
        from twin.execution import rest_of  # noqa: PLC0415 - one rule for both sides

        return {c: rest_of(self.scenario, e.get_pose(), self.scenario.object_of(c).size)
                for c, e in self.objects.items()}

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.scene.step()

