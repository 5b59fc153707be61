"""Covert planning over the bus, as the trial and the via-point imitator ask for it (planner/plan).

`plan(bus, scene, start, goal, grip, transport, ...) -> PlanOutcome`: the planner's verdict (ok and a
reason a person can read) and, on success, the twin's Trajectory message ready for twin/execute.
`scene` is what tracking perceived in this trial (the Scene message): the planner plans on that and
never on the scenario file (issue 11); `perceived_scene` gets it from tracking when the trial has none; a scene without the object's position
or measured size raises NoScene (a perception failure) before the planner is asked.
`reinforce` says whether the planner may publish R(t) for this request (the goal-directed robot's covert
planning does; the via-point imitator's copy must not teach cognition anything).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bus.errors import BusError, RemoteError
from bus.messages import Scene, SceneQuery, Trajectory


class PlanUnavailable(RuntimeError):
    """The planner could not be asked (not on the bus, timed out, or its request failed)."""


@dataclass
class PlanOutcome:
    ok: bool
    reason: str
    trajectory: Trajectory | None = None
    plan_ms: float | None = None
    telemetry: dict = field(default_factory=dict)


class NoScene(PlanUnavailable):
    """Tracking has no scene estimate for this trial (the markers or the object were not seen)."""


async def perceived_scene(bus, timeout: float = 10.0) -> Scene:
    """Tracking's current Scene (tracking/scene_query); NoScene when it has none."""
    try:
        return await bus.request(bus.keys.tracking_scene_query, SceneQuery(), Scene, timeout=timeout)
    except (RemoteError, BusError) as exc:
        raise NoScene(f"no perceived scene from {bus.keys.tracking_scene_query}: {exc}") from exc


async def plan(bus, scene: Scene, start: np.ndarray, goal: str, grip: str, transport: str, *,
               t: float = 0.0, timeout: float = 60.0, reinforce: bool = True, object: str | None = None,
               placed: dict[str, str] | None = None) -> PlanOutcome:
    from bus.messages import PlanReply, PlanRequest

    if not isinstance(scene, Scene):
        raise TypeError(f"scene: expected the perceived bus.messages.Scene, got {type(scene).__name__}")
    unmeasured = [f for f in ("object_position", "object_size") if getattr(scene, f) is None]
    if unmeasured:  # vision saw no object to plan for: a perception failure, not a malformed request
        raise NoScene(f"the scene has no {' and no '.join(unmeasured)} (the object was not measured)")
    req = PlanRequest(t=t, scene=scene, start=np.asarray(start, float), goal=goal, grip=grip,
                      transport=transport, reinforce=reinforce, object=object, placed=dict(placed or {}))
    try:
        reply = await bus.request(bus.keys.planner_plan, req, PlanReply, timeout=timeout)
    except (RemoteError, BusError) as exc:
        raise PlanUnavailable(f"covert planning on {bus.keys.planner_plan}: {exc}") from exc
    return PlanOutcome(reply.ok, reply.reason, reply.trajectory if reply.ok else None,
                       reply.telemetry.get("plan_ms"), dict(reply.telemetry))
