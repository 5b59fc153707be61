"""A sequence of acts planned one after the other (issue 16): act k + 1 starts where act k ended.

Chaining changes only what each act starts from, never how it is planned (planner/act.py, the same
constraints): act k + 1 starts at the posture act k's trajectory ends in (its retreat above the target,
not HOME), and in act k + 1's workspace every object act k + 1 does not move is an obstacle where it
rests then: not moved yet, where it stands; moved already, on the target its act put it (the place
position the planner itself chose for it, `Workspace.place_position`). A placed object's box is shrunk
by ROBOT_MARGIN, as planner/collision.py shrinks the object the hand closes on: act k's retreat ends with
the open hand just off the object it let go of, so keeping the 5 mm margin to it would make act k + 1's
start posture invalid (measured: the thumb within the margin of the red object after PG to high); the
object not yet moved keeps the full margin. The objects are named by colour,
as vision and cognition name them (bus.messages.Decision.object).

Pure numpy (no zenoh, no SAPIEN). Errors: PlannerInputError for a malformed sequence; a step that cannot
be planned is a failed PlanResult whose reason names the act.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from planner.act import PlanResult, plan_act
from planner.errors import PlannerInputError
from planner.network import PostureNetwork
from planner.robot import RobotModel
from planner.search import Budget
from planner.workspace import ROBOT_MARGIN, Box, Workspace


@dataclass(frozen=True)
class ChainAct:
    """One act of a sequence as the planner takes it: the object (colour), grip, primitive, goal."""

    object: str
    grip: str
    primitive: str
    goal: str


def object_box(position, size, name: str) -> Box:
    """The axis-aligned box of an object whose centre is `position` (x, y, z) with extents `size` (m)."""
    c, half = np.asarray(position, float), np.asarray(size, float) / 2
    return Box(name, "object", tuple((c - half).tolist()), tuple((c + half).tolist()))


def act_workspace(base: Workspace, objects: dict[str, tuple[tuple[float, float], tuple[float, float, float]]],
                  placed: dict[str, str], moving: str) -> Workspace:
    """The workspace of the act that moves object `moving`: `base`'s furniture and targets, `moving` as
    the object, every other object of `objects` (colour -> (start x, y), size) as an obstacle at its
    start or, when `placed` names its target, on that target."""
    if moving not in objects:
        raise PlannerInputError(f"moving: no {moving} object among {', '.join(sorted(objects)) or 'none'}")
    for color, goal in placed.items():
        if color not in objects:
            raise PlannerInputError(f"placed: no {color} object among {', '.join(sorted(objects))}")
        if goal not in base.targets:
            raise PlannerInputError(f"placed.{color}: no target {goal!r} (targets: {', '.join(sorted(base.targets))})")
    position, size = objects[moving]
    ws = replace(base, object_position=tuple(position), object_size=tuple(size), others=())
    others = []
    for color, (pos, sz) in sorted(objects.items()):
        if color == moving:
            continue
        view = replace(base, object_position=tuple(pos), object_size=tuple(sz), others=())
        if color in placed:
            grip = np.maximum(np.asarray(sz, float) - 2 * ROBOT_MARGIN, 1e-4)
            others.append(object_box(view.place_position(placed[color]), grip, f"object_{color}"))
        else:
            others.append(object_box(view.object_start(), sz, f"object_{color}"))
    return replace(ws, others=tuple(others))


def plan_chain(model: RobotModel, net: PostureNetwork, base: Workspace,
               objects: dict[str, tuple[tuple[float, float], tuple[float, float, float]]],
               acts: list[ChainAct], start: np.ndarray, bar: bool | None = None,
               budget: Budget = Budget()) -> list[PlanResult]:
    """Plan `acts` in order, each from the end posture of the one before (act 0 from `start`); returns
    one PlanResult per act planned, ending at the first that fails (its reason prefixed with the act)."""
    if not acts:
        raise PlannerInputError("acts: a chain needs at least one act")
    moved = [a.object for a in acts]
    if len(set(moved)) != len(moved):
        raise PlannerInputError(f"acts: an object is moved twice ({', '.join(moved)})")
    results: list[PlanResult] = []
    placed: dict[str, str] = {}
    q = np.asarray(start, float)
    for k, a in enumerate(acts):
        ws = act_workspace(base, objects, placed, a.object)
        r = plan_act(model, net, ws, q, a.grip, a.primitive, a.goal, bar=bar, budget=budget)
        if not r.ok:
            r.reason = f"act {k} ({a.object} {a.grip}+{a.primitive} to {a.goal}): {r.reason}"
            results.append(r)
            return results
        results.append(r)
        placed[a.object] = a.goal
        q = r.trajectory.q[-1].copy()
    return results
