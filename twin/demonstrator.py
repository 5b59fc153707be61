"""The demonstrator in the scene: a kinematic two-colour glove playing `twin.demo_plan`'s act, or the
acts of a sequence one after the other (`twin.demo_sequence`, issue 16: each act carries its own object).

The glove is visual only (a human hand is not simulated; it never pushes anything), the object rides
with it kinematically while held and is handed back to physics at release, so where it comes to rest is
what PhysX says. The bar is set as the demonstration says it is for the human; the occluder comes up
after the grasp when asked (in a sequence: after the grasp of the first act that asks) and stays until
the world is reset. Errors: `DemonstrationError`.
"""

from __future__ import annotations

import numpy as np
import sapien

from twin import demo_plan, demo_sequence
from twin.demo_plan import BACK, GLOVE, PALM, SLEEVE
from twin.demo_sequence import SequencePlan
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
        self.plan: SequencePlan | None = None
        self._held: str | None = None  # the colour of the object the glove holds
        self.glove.set_pose(sapien.Pose(demo_plan.rest_pose(world.scenario)))

    def start(self) -> SequencePlan:
        """Plan the scenario's demonstration (every act of a sequence), refuse one the hand cannot do,
        set the bar for the human."""
        scenario = self.world.scenario
        try:
            plan = playable(scenario)
        except demo_plan.ClearanceError as exc:
            raise DemonstrationError(str(exc)) from exc
        if plan.occluded_from() is not None and self.occluder_pose is None:
            raise DemonstrationError("demonstration.occlusion: 'after-grasp' needs an occluder pose")
        self.world.set_bar(plan.bar)
        self.plan, self._held = plan, None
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
        held = plan.holding(t)
        if self._held is not None and held != self._held:
            self.world.release(self._held)
        if held is not None:
            self.world.hold(held, sapien.Pose(plan.object_pose(t)))
        self._held = held
        shade = plan.occluded_from()
        if shade is not None and t >= shade and not self.world.occluder_shown:
            self.world.show_occluder(self.occluder_pose)
        return "done" if t >= plan.duration else plan.segment_at(t).phase


def playable(scenario) -> SequencePlan:
    """The one feasibility test of what the demonstrator plays: a single act as twin.demo_plan checks it
    (against the furniture), a sequence (or a world of several objects) as twin.demo_sequence does."""
    if scenario.acts or scenario.others:
        return demo_sequence.playable(scenario)
    p = demo_plan.playable(scenario)
    return SequencePlan((p,), (0.0,), (scenario.object.color,))
