"""The demonstrator in the scene: a kinematic two-colour glove playing `twin.demo_plan`'s act.

The glove is visual only (a human hand is not simulated; it never pushes anything), the object rides
with it kinematically while held and is handed back to physics at release, so where it comes to rest is
what PhysX says. The bar is set as the demonstration says it is for the human; the occluder comes up
after the grasp when asked and stays until the world is reset. Errors: `DemonstrationError`.
"""

from __future__ import annotations

import numpy as np
import sapien

from twin import demo_plan
from twin.demo_plan import BACK, GLOVE, PALM, SLEEVE, Plan
from twin.scenario import GLOVE_BACK, GLOVE_PALM
from twin.world import World, WorldError, _render_material

SLEEVE_RGB = (0.35, 0.35, 0.38)
COLOURS = {PALM: GLOVE_PALM, BACK: GLOVE_BACK, SLEEVE: SLEEVE_RGB}


class DemonstrationError(WorldError):
    """A demonstration that cannot be played (e.g. the hand would pass through the bar)."""


class Demonstrator:
    """The glove actor in `world`; `start()` plans and checks the act, `update(t)` poses it at time t.

    `occluder_pose` (world-from-screen 4x4, e.g. `twin.cameras.occluder_pose(rig)`) is where the screen
    goes for a demonstration with occlusion "after-grasp".
    """

    def __init__(self, world: World, occluder_pose: np.ndarray | None = None):
        self.world = world
        self.occluder_pose = None if occluder_pose is None else sapien.Pose(np.asarray(occluder_pose, float))
        builder = world.scene.create_actor_builder()
        for box in GLOVE:
            builder.add_box_visual(sapien.Pose(box.matrix()), box.half, _render_material(COLOURS[box.part]))
        self.glove = builder.build_kinematic("demonstrator")
        self.plan: Plan | None = None
        self._held = False
        self.glove.set_pose(sapien.Pose(demo_plan.rest_pose(world.scenario)))

    def start(self) -> Plan:
        """Plan the scenario's demonstration, refuse one the hand cannot do, set the bar for the human."""
        scenario = self.world.scenario
        try:
            plan = demo_plan.playable(scenario)
        except demo_plan.ClearanceError as exc:
            raise DemonstrationError(str(exc)) from exc
        if plan.occlusion == "after-grasp" and self.occluder_pose is None:
            raise DemonstrationError("demonstration.occlusion: 'after-grasp' needs an occluder pose")
        self.world.set_bar(plan.bar)
        self.plan, self._held = plan, False
        self.update(0.0)
        return plan

    @property
    def duration(self) -> float:
        return 0.0 if self.plan is None else self.plan.duration

    def update(self, t: float) -> str:
        """Pose glove, object and occluder for demonstration time t (s); returns the phase name."""
        plan = self.plan
        if plan is None:
            raise DemonstrationError("Demonstrator.update: call start() first")
        self.glove.set_pose(sapien.Pose(plan.hand_pose(t)))
        if plan.holding(t):
            self.world.hold_object(sapien.Pose(plan.object_pose(t)))
            self._held = True
        elif self._held:
            self.world.release_object()
            self._held = False
        if plan.occlusion == "after-grasp" and t >= plan.grasp_time and not self.world.occluder_shown:
            self.world.show_occluder(self.occluder_pose)
        return "done" if t >= plan.duration else plan.segment_at(t).phase
