"""The via-point imitator: the paper's comparison (MODEL.md section 6), a robot that copies the
demonstrator's path and means instead of inferring the goal.

From the same observation the goal-directed robot had (tracking's Evidence and Scene of one trial) it
copies what it saw, and nothing else:
- the means: the grip and the transport vision classified;
- the path: the object's positions while it was seen, whose end point is where the copy must put the
  object (the target whose surface lies nearest to that end point, within `ViaPointParams.reach`).
Then it asks the planner for exactly that (grip, transport, end point), with `reinforce` off (the copy
teaches cognition nothing), and executes the trajectory on the twin when one exists. Its failures are the
real ones: with the act occluded after the grasp there is no transport and no end point to copy
(experiment 2); copying FG to the high target that the human reached with the bar removed asks the planner
for a side grasp into the robot's bar, which its geometry refuses or the physics reports as a collision
(experiment 3).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from services.protocol import plan_client


@dataclass(frozen=True)
class ViaPointParams:
    """`reach` (m): how near the copied end point must be to a target surface to count as that target;
    0.06 m is a bit more than half a target's 0.10 m footprint, so an object resting anywhere on a pad
    maps to it while a path that ends in mid-air or at the start maps to none."""

    reach: float = 0.06


@dataclass
class Copy:
    """What the imitator copied (None where there was nothing to copy) and why it could not, if so."""

    grip: str | None
    transport: str | None
    goal: str | None
    path: list[list[float]] = field(default_factory=list)  # object positions seen while carried (m)
    missing: str = ""  # why there is nothing to copy ("" when the copy is complete)

    @property
    def complete(self) -> bool:
        return not self.missing


def copy_demonstration(evidence, targets: dict[str, list[float]] | None,
                       params: ViaPointParams = ViaPointParams()) -> Copy:
    """The copy of one observed demonstration: `evidence` in arrival order, `targets` from the Scene."""
    grip = transport = None
    path: list[list[float]] = []
    for ev in evidence:
        if ev.grip_visible and ev.grip is not None:
            grip = ev.grip
        if ev.transport_visible and ev.transport is not None:
            transport = ev.transport
        if ev.object is not None:
            path.append([float(v) for v in ev.object])
    missing = []
    if grip is None:
        missing.append("no grasp was seen")
    if transport is None:
        missing.append("no transport was seen")
    goal = None
    if not path:
        missing.append("the object was never seen")
    elif not targets:
        missing.append("no target was seen")
    else:
        end = np.asarray(path[-1])
        names = sorted(targets)
        gaps = [float(np.linalg.norm(end - np.asarray(targets[n][:3]))) for n in names]
        best = int(np.argmin(gaps))
        if gaps[best] <= params.reach:
            goal = names[best]
        else:
            missing.append(f"the path ends at ({end[0]:.2f}, {end[1]:.2f}, {end[2]:.2f}) m, "
                           f"{gaps[best]:.2f} m from the nearest target")
    return Copy(grip, transport, goal, path, "; ".join(missing))


@dataclass
class ViaPointRecord:
    experiment: str
    copy: Copy
    plan: plan_client.PlanOutcome | None = None
    outcome: object | None = None  # bus.messages.Outcome
    demonstrated_goal: str | None = None

    @property
    def success(self) -> bool:
        o = self.outcome
        return bool(o is not None and o.placed_at == self.demonstrated_goal and o.collisions == 0)

    def why(self) -> str:
        if not self.copy.complete:
            return f"nothing to copy: {self.copy.missing}"
        if self.plan is not None and not self.plan.ok:
            return f"infeasible copy: {self.plan.reason}"
        o = self.outcome
        if o is not None and o.collisions:
            return f"collided: {', '.join(o.contacts[:3])}"
        return "" if self.success else f"placed at {o.placed_at if o else None}"

    def row(self) -> dict:
        o, c = self.outcome, self.copy
        return {"experiment": self.experiment,
                "copied": {"grip": c.grip, "transport": c.transport, "goal": c.goal},
                "outcome": {"placed_at": o.placed_at if o else None, "collisions": o.collisions if o else 0,
                            "success": self.success},
                "why": self.why()}


async def imitate(trial, rec, params: ViaPointParams = ViaPointParams()) -> ViaPointRecord:
    """Copy trial record `rec`'s observation and, when the copy is complete, plan and execute it."""
    obs = rec.observation
    targets = obs.scene.targets if obs.scene is not None else None
    copy = copy_demonstration([ev for _, ev in obs.evidence], targets, params)
    vp = ViaPointRecord(rec.experiment, copy, demonstrated_goal=rec.scenario.demonstration.goal)
    if copy.complete:
        vp.plan = await plan_client.plan(trial.bus, rec.scenario, trial.start_posture(), copy.goal, copy.grip,
                                         copy.transport, t=trial.sim_t, reinforce=False,
                                         timeout=trial.timeouts.plan)
        if vp.plan.ok:
            vp.outcome = await trial.execute(rec, vp.plan, step="viapoint")
    await trial.event(rec, "result", f"via-point imitator: {vp.why() or 'success'}", viapoint=vp.row())
    return vp
