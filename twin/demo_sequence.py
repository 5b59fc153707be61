"""A demonstrated sequence of acts (issue 16) as pure geometry: one `twin.demo_plan` act after another.

Each act is planned as the single-act demonstrator plans it, on the act's own view of the world
(`act_scenario`: the object the act moves as the scenario's `object`, its grip, transport, goal and
occlusion, the shared bar), and the hand plays the acts back to back: every act ends at a rest pose and
act k + 1's first reach sets off from the rest pose act k ended in. The other objects are obstacles for the hand and the
carried object: those not moved yet where they stand, those moved already on the target their act put
them on. `playable` refuses a sequence the hand cannot play (ClearanceError naming the act, the
obstacle, phase and time); `twin.scenario.check` and the twin's demonstrator apply it.

Why each act draws its own human variation from seed + act: the same scenario gives the same sequence,
and two acts of one demonstration differ as two grasps of one person do (twin.demo_plan's jitter).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from twin import demo_plan, layout
from twin.demo_plan import ClearanceError, Plan, Segment
from twin.scenario import ActSpec, DemonstrationSpec, Scenario


def act_scenario(s: Scenario, k: int) -> Scenario:
    """Act k of `s` as a single-act scenario: its object alone (at its start), its demonstration keys."""
    acts = s.sequence
    if not 0 <= k < len(acts):
        raise IndexError(f"act {k}: the sequence has {len(acts)} act(s)")
    a: ActSpec = acts[k]
    demo = DemonstrationSpec(grip=a.grip, transport=a.transport, goal=a.goal, bar=s.demonstration.bar,
                             occlusion=a.occlusion)
    return replace(s, seed=s.seed + k, object=s.object_of(a.object), others=(), acts=(), demonstration=demo)


def resting_before(s: Scenario, k: int) -> dict[str, str | None]:
    """Where each object rests when act k begins: colour -> target name (moved by an earlier act) or
    None (still at its start)."""
    where: dict[str, str | None] = {o.color: None for o in s.objects}
    for a in s.sequence[:k]:
        where[a.object] = a.goal
    return where


def other_boxes(s: Scenario, k: int) -> tuple[layout.Box, ...]:
    """The objects act k does not move, as boxes where they rest when it begins."""
    moving = s.sequence[k].object
    boxes = []
    for color, at in resting_before(s, k).items():
        if color != moving:
            view = replace(s, object=s.object_of(color), others=(), acts=())
            box = layout.object_box(view, at)
            boxes.append(replace(box, name=f"object_{color}"))
    return tuple(boxes)


@dataclass(frozen=True)
class SequencePlan:
    """The acts' plans back to back: act k runs from `starts[k]` for `plans[k].duration` s.

    The same questions as a `demo_plan.Plan` (duration, segment_at, hand_pose, holding, object_pose),
    plus which act is playing and which object it holds."""

    plans: tuple[Plan, ...]
    starts: tuple[float, ...]
    objects: tuple[str, ...]  # the colour each act moves

    @property
    def duration(self) -> float:
        return self.starts[-1] + self.plans[-1].duration

    @property
    def bar(self) -> bool:
        return self.plans[0].bar

    def act_at(self, t: float) -> int:
        """The act playing at time t (the last one after the end)."""
        return max(0, int(np.searchsorted(self.starts, t, side="right")) - 1)

    def local(self, t: float) -> tuple[int, float]:
        k = self.act_at(t)
        return k, t - self.starts[k]

    def grasp_time_of(self, k: int) -> float:
        """When act k's hand has closed on its object (its occluder may come up from here)."""
        return self.starts[k] + self.plans[k].grasp_time

    @property
    def grasp_time(self) -> float:
        """Act 0's grasp time (what a single-act plan's `grasp_time` is)."""
        return self.plans[0].grasp_time

    @property
    def occlusion(self) -> str:
        """Act 0's occlusion (a single-act plan's)."""
        return self.plans[0].occlusion

    def occluded_from(self) -> float | None:
        """The first time an act with occlusion after-grasp has grasped (the screen stays up from then)."""
        times = [self.grasp_time_of(k) for k, p in enumerate(self.plans) if p.occlusion == "after-grasp"]
        return min(times) if times else None

    def segment_at(self, t: float) -> Segment:
        k, u = self.local(t)
        return self.plans[k].segment_at(u)

    def hand_pose(self, t: float) -> np.ndarray:
        k, u = self.local(t)
        return self.plans[k].hand_pose(u)

    def holding(self, t: float) -> str | None:
        """The colour of the object the hand holds at time t, or None."""
        k, u = self.local(t)
        return self.objects[k] if self.plans[k].holding(u) else None

    def object_pose(self, t: float) -> np.ndarray:
        k, u = self.local(t)
        return self.plans[k].object_pose(u)


def plan(s: Scenario) -> SequencePlan:
    """Every act of `s` planned on its own view of the world, back to back (deterministic in s.seed)."""
    plans, starts, t = [], [], 0.0
    for k in range(len(s.sequence)):
        p = demo_plan.plan(act_scenario(s, k))
        if plans:  # the hand sets off from where the last act left it (each act draws its own rest pose)
            first = replace(p.segments[0], a=plans[-1].segments[-1].b)
            p = replace(p, segments=(first, *p.segments[1:]))
        plans.append(p)
        starts.append(t)
        t += p.duration
    return SequencePlan(tuple(plans), tuple(starts), tuple(a.object for a in s.sequence))


def playable(s: Scenario) -> SequencePlan:
    """The sequence planned and every act checked against the furniture and the other objects where
    they rest then; ClearanceError names the act (0-based) and what is in the way."""
    sp = plan(s)
    for k, p in enumerate(sp.plans):
        try:
            demo_plan.check_clearance(act_scenario(s, k), p, extra=other_boxes(s, k))
        except ClearanceError as exc:
            raise ClearanceError(f"act {k} ({sp.objects[k]} object): {exc}") from exc
    return sp
