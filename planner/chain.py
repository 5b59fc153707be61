"""A sequence of acts planned one after the other (issue 16): act k + 1 starts where act k ended.

Chaining changes only what each act starts from, never how it is planned (planner/act.py, the same
constraints): act k + 1 starts at the posture act k's trajectory ends in (its retreat above the target,
not HOME), and in act k + 1's workspace every object act k + 1 does not move is an obstacle where it
rests then: not moved yet, where it stands; moved already, on the target its act put it (the place
position the planner itself chose for it, `Workspace.place_position`), each with the full ROBOT_MARGIN
of planner/collision.py. The objects are named by colour, as vision and cognition name them
(bus.messages.Decision.object).

The depart (`plan_resumed`): act k's retreat ends with the open hand just off the object it let go of
(measured: after PG to high the thumb is within the 5 mm margin of the red object), so act k + 1's start
is not a valid posture with that object at full margin. Planning the reach against a box shrunk by the
margin instead (the first version) let the reach sweep the hand past the released object at no
clearance: on the stack, sequence-order's act 1 touched the red object 0.04 s into its execution.
Instead act k + 1 begins with a depart: a straight move of the flange up (UP, away from the object it
released from above or beside, DEPART_STEP m at a time, as goals.offset_paths moves it) until the open
hand is clear of every object at full margin, checked on the way against the released objects' boxes
shrunk by the margin (leaving, the hand may start within it, never move into them; it may even start
overlapping one, as the open thumb does after a PG release of an object wider than the grasp frames'
tuning, beside its near face: straight up, the overlap can only shrink, so the depart is valid once
every posture after its first clear one stays clear); the act is then
planned from the depart's end with every margin, and its trajectory starts with the depart. At most
DEPART_MAX_M: the APPROACH retreat distance (0.06 m) again plus the 5 mm margin and perception's
error, rounded up to 0.10 m; a start the depart cannot clear is a failed plan that says so.

Pure numpy (no zenoh, no SAPIEN). Errors: PlannerInputError for a malformed sequence; a step that cannot
be planned is a failed PlanResult whose reason names the act.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from planner.act import Phase, PlanResult, Segment, Trajectory, plan_act
from planner.collision import scene_from
from planner.constraint import Constraint, interpolate
from planner.errors import PlannerInputError
from planner.goals import offset_paths
from planner.grasp import UP
from planner.network import PostureNetwork
from planner.robot import RobotModel
from planner.search import Budget
from planner.trajectory import segment_durations
from planner.workspace import ROBOT_MARGIN, Box, Workspace

DEPART_STEP = 0.01  # m between the depart's IK poses (goals.offset_paths' step)
DEPART_MAX_M = 0.10  # m: the longest depart (see the module docstring)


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
                  placed: dict[str, str], moving: str, leaving: bool = False) -> Workspace:
    """The workspace of the act that moves object `moving`: `base`'s furniture and targets, `moving` as
    the object, every other object of `objects` (colour -> (start x, y), size) as an obstacle at its
    start or, when `placed` names its target, on that target; `leaving`: the placed objects' boxes
    shrunk by ROBOT_MARGIN (what the depart is checked against, see the module docstring)."""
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
            box = np.maximum(np.asarray(sz, float) - 2 * ROBOT_MARGIN, 1e-4) if leaving else sz
            others.append(object_box(view.place_position(placed[color]), box, f"object_{color}"))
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
        r = plan_resumed(model, net, base, objects, placed, a, q, bar=bar, budget=budget)
        if not r.ok:
            r.reason = f"act {k} ({a.object} {a.grip}+{a.primitive} to {a.goal}): {r.reason}"
            results.append(r)
            return results
        results.append(r)
        placed[a.object] = a.goal
        q = r.trajectory.q[-1].copy()
    return results


def depart(model: RobotModel, ws: Workspace, leaving: Workspace, start: np.ndarray,
           bar: bool | None = None) -> tuple[Phase | None, str]:
    """The depart from `start` (module docstring): (Phase: the path (P, 6) from `start` to the first
    posture valid for the open hand in `ws` (one posture when `start` already is) and the constraint of
    `leaving` it was checked under; ""), or (None, why not)."""
    q = np.asarray(start, float)
    c_full = Constraint(model, scene_from(ws, bar, object_at="start"), "open", None)
    c_leave = Constraint(model, scene_from(leaving, bar, object_at="start"), "open", None)
    if bool(c_full.valid(q[None])[0]):
        return Phase(q[None], c_leave), ""
    paths, ok = offset_paths(model, q[None], DEPART_MAX_M * UP, step=DEPART_STEP)
    clear = np.nonzero(c_full.valid(paths[0]))[0] if ok[0] else ()
    if len(clear) == 0:
        why = "no inverse kinematics" if not ok[0] else f"still {c_full.why(paths[0][-1])}"
        return None, f"no depart up to {DEPART_MAX_M} m from the start: {why}"
    path = paths[0][: int(clear[0]) + 1]
    dense = np.concatenate([path[:1], *(interpolate(a, b)[1:] for a, b in zip(path[:-1], path[1:]))])
    ok = c_leave.valid(dense)
    out = int(np.argmax(ok)) if ok.any() else len(ok)  # the first posture out of every released object
    if out == len(ok) or not ok[out:].all():
        bad = dense[out:][int(np.argmin(ok[out:]))] if out < len(ok) else dense[-1]
        return None, f"the depart from the start hits: {c_leave.why(bad)}"
    return Phase(path, c_leave), ""


def plan_resumed(model: RobotModel, net: PostureNetwork, base: Workspace,
                 objects: dict[str, tuple[tuple[float, float], tuple[float, float, float]]],
                 placed: dict[str, str], act: ChainAct, start: np.ndarray, bar: bool | None = None,
                 budget: Budget = Budget()) -> PlanResult:
    """One act of a sequence from `start` (where the last act ended) with `placed` already put down: the
    depart, then planner.act.plan_act from its end at full margin; the trajectory starts with the depart
    (its segment "depart", the hand open as the last act left it)."""
    ws = act_workspace(base, objects, placed, act.object)
    q = np.asarray(start, float)
    if not placed:
        return plan_act(model, net, ws, q, act.grip, act.primitive, act.goal, bar=bar, budget=budget)
    leave, why = depart(model, ws, act_workspace(base, objects, placed, act.object, leaving=True), q, bar)
    if leave is None:
        return PlanResult(False, why, None, {"plan_ms": 0.0})
    r = plan_act(model, net, ws, leave.path[-1], act.grip, act.primitive, act.goal, bar=bar, budget=budget)
    r.telemetry["depart_m"] = float(DEPART_STEP * (len(leave.path) - 1))
    if not r.ok or len(leave.path) == 1:
        return r
    r.trajectory = with_depart(model, leave.path, r.trajectory)
    r.phases = {"depart": leave, **r.phases}
    return r


def with_depart(model: RobotModel, path: np.ndarray, traj: Trajectory) -> Trajectory:
    """`traj` preceded by the straight move `path` (ending where `traj` starts), timed as act.py times
    its straight phases (trajectory.segment_durations)."""
    t = np.concatenate([[0.0], np.cumsum(segment_durations(path, model.max_speed))])
    n, dt = len(path) - 1, float(t[-1])
    segments = [Segment("depart", 0, n)] + [Segment(s.name, s.first + n, s.last + n) for s in traj.segments]
    return Trajectory(np.concatenate([t, traj.times[1:] + dt]), np.concatenate([path, traj.q[1:]]), segments,
                      traj.grip, traj.close_at + dt, traj.close_s, traj.open_at + dt, traj.open_s)
