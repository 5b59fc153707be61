"""Covert planning of a whole act: start -> pre-grasp -> grasp at X1 -> transport with the primitive ->
place at the goal -> retreat (MODEL.md section 5, ARCHITECTURE.md section 5).

`plan_act` returns a PlanResult: success with a time-parameterised trajectory, or failure with a reason
a person can read ("no collision-free place posture for PG at target low: palm hits bar"). The result
is the reinforcement signal for the cognition; an unreachable goal is a failure, never an exception
(only malformed arguments raise PlannerInputError). The hand's joints are not planned: the trajectory
carries the grip and when the hand closes and opens, and the twin runs the grip's synergy.

The act is planned in a `Workspace` (planner/workspace.py): the scene as perception reported it, never
a scenario file. Phases and their constraints (scene S = table, bridge, targets; O = the object at its start):
  reach     start -> pre-grasp     hand open, S + O, no primitive        (posture network)
  approach  pre-grasp -> grasp     hand open, S (the hand meets the object), straight
  close     dwell CLOSE_S at the grasp
  lift      grasp -> LIFT up       hand closed holding the object, S, the primitive, straight
  transport lift -> pre-place      the same                                (posture network)
  lower     pre-place -> place     the same, straight
  open      dwell OPEN_S at the place  the place posture with the hand opening ("opening-<grip>": its
                                       fingers' sweep, planner/robot.py), S
  retreat   place -> APPROACH back hand open, S, straight
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from planner.collision import scene_from
from planner.constraint import Constraint, first_invalid, paths_valid_each, valid_each
from planner.errors import PlannerInputError
from planner.goals import PostureSet, grasp_holds, offset_paths_each, posture_sets
from planner.grasp import APPROACH, LIFT, UP, approach_direction, check_grip, flange_rotations
from planner.network import PostureNetwork
from planner.primitive import check_primitive
from planner.robot import RobotModel
from planner.search import Budget, connect
from planner.trajectory import path_length, segment_durations, shortcut
from planner.workspace import Workspace, check

CLOSE_S = 0.8  # s the hand takes to close (the twin's synergy)
OPEN_S = 0.5
MAX_FAMILIES = 2  # hand orientations tried for the transport, best first


class Segment(NamedTuple):
    """One phase of a Trajectory: its name and its first and last waypoint index."""

    name: str
    first: int
    last: int


class Phase(NamedTuple):
    """One phase of a planned act: its joint path (P, 6) rad and the Constraint it was checked under."""

    path: np.ndarray
    constraint: Constraint


@dataclass
class Trajectory:
    """Waypoints (W, 6) rad at times (W,) s, rest-to-rest minimum-jerk between them."""

    times: np.ndarray
    q: np.ndarray
    segments: list[Segment]
    grip: str
    close_at: float  # s: the hand starts closing (arrived at the grasp)
    close_s: float
    open_at: float  # s: the hand starts opening (arrived at the place)
    open_s: float

    @property
    def duration(self) -> float:
        return float(self.times[-1])


@dataclass
class PlanResult:
    ok: bool
    reason: str
    trajectory: Trajectory | None = None
    telemetry: dict = field(default_factory=dict)
    phases: dict[str, Phase] = field(default_factory=dict)  # phase name -> Phase, for checks


def _fail(reason: str, tele: dict, t0: float) -> PlanResult:
    tele["plan_ms"] = 1e3 * (time.perf_counter() - t0)
    return PlanResult(False, reason, None, tele)


def _check_inputs(model: RobotModel, ws: Workspace, start, grip, primitive, goal) -> np.ndarray:
    check_grip(grip)
    check_primitive(primitive)
    if not isinstance(ws, Workspace):
        raise PlannerInputError(f"workspace: expected a planner.workspace.Workspace, got {type(ws).__name__}")
    check(ws)
    if goal not in ws.targets:
        known = ", ".join(sorted(ws.targets)) or "none (no target was perceived)"
        raise PlannerInputError(f"goal: expected one of {known}, got {goal!r}")
    q = np.asarray(start, float)
    if q.shape != (model.dof,) or not np.all(np.isfinite(q)):
        raise PlannerInputError(f"start: expected a finite ({model.dof},) posture in rad, got {np.shape(start)}")
    if np.any(q < model.lower - 1e-9) or np.any(q > model.upper + 1e-9):
        bad = int(np.argmax((q < model.lower) | (q > model.upper)))
        raise PlannerInputError(f"start: joint {model.joints[bad].name} = {q[bad]:.3f} rad is outside its limits")
    return q


@dataclass(frozen=True)
class Family:
    """The grasps of one hand orientation at X1 (P_G1): the hold (where the object sits in the hand),
    the reach-side approach paths (pre-grasp -> grasp, (P, n, 6)) and the lift paths (grasp -> lift)."""

    grasp: PostureSet
    approaches: np.ndarray
    lifts: np.ndarray


@dataclass(frozen=True)
class PlacePlan:
    """A family with the place postures that go with it: lowering paths (pre-place -> place, (Q, n, 6))
    and retreat paths (place -> back), row for row."""

    family: Family
    lowers: np.ndarray
    retreats: np.ndarray


@dataclass
class Prepared:
    """The IK phase of an act: per hand orientation, the approach and lift paths at X1 and the lowering
    and retreat paths at the goal (or why there are none); `plans` best first."""

    ok: bool
    reason: str
    telemetry: dict
    c_reach: Constraint
    c_open: Constraint
    carry: object  # hold -> the transport Constraint
    plans: list[PlacePlan]


def prepare_act(model: RobotModel, ws: Workspace, grip: str, primitive: str, goal: str,
                bar: bool | None = None) -> Prepared:
    """Goal posture sets and the straight phases of an act (no network search)."""
    tele: dict = {"grip": grip, "primitive": primitive, "goal": goal}
    s_free = scene_from(ws, bar, object_at=None)
    s_reach = scene_from(ws, bar, object_at="start")
    c_reach = Constraint(model, s_reach, "open", None)
    c_open = Constraint(model, s_free, "open", None)
    size = np.asarray(ws.object_size, float)
    x1 = ws.object_start()
    rots, holds = grasp_holds(model, grip, x1, size)

    def carry(h):
        return Constraint(model, s_free, "closed", h, primitive)

    def no(reason: str) -> Prepared:
        return Prepared(False, reason, tele, c_reach, c_open, carry, [])

    # --- grasp at X1 (P_G1) with its pre-grasp and lift neighbours
    grasps = posture_sets(model, grip, x1, holds, rots, carry)
    families = []
    paths = _offsets(model, grip, grasps)
    # the checks batched over every candidate of every set (constraint.paths_valid_each: the same answers)
    sets = [(ps, back, up, np.nonzero(ok1 & ok2)[0]) for ps, (back, ok1, up, ok2) in zip(grasps, paths) if len(ps.q)]
    at_grasp = valid_each([c_reach] * len(sets), [back[cand, -1] for _, back, _, cand in sets])
    backs = paths_valid_each([c_open] * len(sets), [back[cand] for _, back, _, cand in sets])
    lifts = paths_valid_each([carry(ps.held) for ps, *_ in sets], [up[cand] for _, _, up, cand in sets])
    for (ps, back, up, cand), f1, f2, f3 in zip(sets, at_grasp, backs, lifts):
        keep = cand[f1 & f2 & f3]
        if len(keep):
            families.append(Family(ps, back[keep][:, ::-1], up[keep]))
    tele["grasp_postures"] = int(sum(len(f.approaches) for f in families))
    if not families:
        if sum(ps.solved for ps in grasps) == 0:
            return no(f"the object at X1 is out of reach for {grip}")
        if not any(len(ps.q) for ps in grasps):
            rejected: dict = {}  # the reasons, worked out now that they are needed (in set order)
            for ps in grasps:
                for k, v in ps.rejected.items():
                    rejected[k] = rejected.get(k, 0) + v
            why = max(rejected, key=rejected.get) if rejected else "no inverse kinematics solution"
            return no(f"no collision-free grasp posture for {grip} at the object: {why}")
        return no(f"no collision-free approach or lift for {grip} at the object")

    # --- place at the goal (P_G2 / P_G3) with its pre-place and retreat neighbours: the target's
    # centre first, points off it only when the centre has no place posture
    plans, reasons, solved = [], [], 0
    for target in ws.place_positions(goal):
        plans, why_not, n = _place_plans(model, grip, target, families, carry, c_open)
        solved += n
        reasons.append(why_not)
        if plans:
            tele["place_offset_m"] = float(np.linalg.norm(target - ws.place_position(goal)))
            break
    tele["place_postures"] = int(sum(len(p.lowers) for p in plans))
    if not plans:
        if solved == 0:
            return no(f"target {goal} is out of reach for {grip}")
        place_rejected: dict = {}  # the reasons, worked out now that they are needed (in the order met)
        for why_not in reasons:
            for k, v in why_not().items():
                place_rejected[k] = place_rejected.get(k, 0) + v
        why = max(place_rejected, key=place_rejected.get) if place_rejected else "no valid pre-place or retreat"
        return no(f"no collision-free place posture for {grip} at target {goal}: {why}")

    # --- transport on the posture network, then the reach to the chosen grasp
    plans.sort(key=lambda p: -len(p.lowers))
    return Prepared(True, "ok", tele, c_reach, c_open, carry, plans)


def _place_plans(model: RobotModel, grip: str, target: np.ndarray, families: list[Family], carry,
                 c_open: Constraint) -> tuple[list[PlacePlan], object, int]:
    """Place postures putting the object's centre at `target` for each family (one batched IK), with
    their checked lowering and retreat paths; also a function giving why the others were rejected
    (reason -> count, worked out only when called: a failure's reason) and how many IK solved."""
    place_rots = flange_rotations(model, grip, target)
    plans, solved, rejects = [], 0, []
    c_opening = Constraint(model, c_open.scene, f"opening-{grip}", None)
    flat_holds = [f.grasp.held for f in families for _ in place_rots]
    flat_rots = np.concatenate([place_rots for _ in families])
    all_sets = posture_sets(model, grip, target, flat_holds, flat_rots, carry)  # one batched IK
    all_paths = _offsets(model, grip, all_sets)  # place -> retreat, place -> pre-place
    # every set's checks in one batched test per stage (constraint.paths_valid_each / valid_each: the
    # same answers as one call per set): lowering first, the retreat only where it passed, then the
    # hand opening at the place, which sweeps its fingers out (robot.py "opening-<grip>")
    c_carries = [carry(fam.grasp.held) for fam in families]
    jobs = [(k, n, s, up, back, np.nonzero(ok1 & ok2)[0])
            for k, (s, (back, ok2, up, ok1)) in enumerate(zip(all_sets, all_paths))
            for n in (k // len(place_rots),) if len(s.q)]
    lowering_all = paths_valid_each([c_carries[n] for _, n, *_ in jobs], [up[cand] for *_, up, _, cand in jobs])
    retreat_all = paths_valid_each([c_open] * len(jobs),
                                   [back[cand[low]] for (*_, back, cand), low in zip(jobs, lowering_all)])
    placed_all = [cand[low][ret] for (*_, cand), low, ret in zip(jobs, lowering_all, retreat_all)]
    free_all = valid_each([c_opening] * len(jobs), [up[placed, 0] for (*_, up, _, _), placed in zip(jobs, placed_all)])
    checked = {k: (low, ret, free) for (k, *_), low, ret, free in zip(jobs, lowering_all, retreat_all, free_all)}
    for n, fam in enumerate(families):
        c_carry = c_carries[n]
        sets = all_sets[n * len(place_rots):(n + 1) * len(place_rots)]
        lowers, retreats = [], []
        for k, (s, (back, ok2, up, ok1)) in enumerate(zip(sets, all_paths[n * len(place_rots):(n + 1) * len(place_rots)]),
                                                      start=n * len(place_rots)):
            solved += s.solved
            if len(s.q) == 0:
                rejects.append((s, None))
                continue
            cand = np.nonzero(ok1 & ok2)[0]
            lowering, passed, free = checked[k]
            retreat = np.zeros(len(cand), bool)
            retreat[lowering] = passed
            placed = cand[lowering & retreat]
            rejects.append((s, (c_carry, up[cand[~lowering]], cand[~lowering],
                                back[cand[lowering & ~retreat]], cand[lowering & ~retreat],
                                up[placed[~free], 0], placed[~free])))
            for i in placed[free]:
                lowers.append(up[i][::-1])
                retreats.append(back[i])
        if lowers:
            plans.append(PlacePlan(fam, np.array(lowers), np.array(retreats)))

    def why_not() -> dict:
        place_rejected: dict = {}
        for s, paths in rejects:
            for k, v in s.rejected.items():
                place_rejected[k] = place_rejected.get(k, 0) + v
            if paths is None:
                continue
            c_carry, up_bad, i_up, back_bad, i_back, open_bad, i_open = paths
            why = dict(zip(i_up, (f"lowering onto the target: {w}" for w in first_invalid(c_carry, up_bad))))
            why.update(zip(i_back, (f"retreat with the open hand: {w}" for w in first_invalid(c_open, back_bad))))
            if len(i_open):
                why.update(zip(i_open, (f"opening the hand: {w}" for w in c_opening.whys(open_bad))))
            for i in sorted(why):  # counted in candidate order: the most frequent reason, ties to the first
                place_rejected[why[i]] = place_rejected.get(why[i], 0) + 1
        return place_rejected

    return plans, why_not, solved


def _offsets(model: RobotModel, grip: str, sets: list[PostureSet]) -> list[tuple]:
    """For each posture set: (back, ok_back, up, ok_up), the straight moves of its postures APPROACH
    back along the approach direction (grasp -> pre-grasp, place -> retreat) and LIFT up (grasp -> lift,
    place -> pre-place), from goals.offset_paths_each; one batched IK per step for all the sets' postures
    (each posture's path is what its own call would give: the IK rows are independent)."""
    q = np.concatenate([s.q for s in sets]) if sets else np.zeros((0, model.dof))
    back_dir = np.concatenate([np.tile(-APPROACH * approach_direction(model, grip, s.rot_f), (len(s.q), 1))
                               for s in sets]) if sets else np.zeros((0, 3))
    (back, ok_back), (up, ok_up) = offset_paths_each(model, [(q, back_dir), (q, LIFT * UP)])
    out, i = [], 0
    for s in sets:
        j = i + len(s.q)
        out.append((back[i:j], ok_back[i:j], up[i:j], ok_up[i:j]))
        i = j
    return out


def plan_act(model: RobotModel, net: PostureNetwork, ws: Workspace, start: np.ndarray, grip: str,
             primitive: str, goal: str, bar: bool | None = None, budget: Budget = Budget()) -> PlanResult:
    """Plan the act of moving the object of workspace `ws` from its start to target `goal` with `grip`
    and `primitive` ("AT" | "BT" | "direct"); `bar` overrides whether the bar is there for the robot."""
    t0 = time.perf_counter()
    q0 = _check_inputs(model, ws, start, grip, primitive, goal)
    prep = prepare_act(model, ws, grip, primitive, goal, bar)
    tele = dict(prep.telemetry, network_size=net.size)
    if not prep.ok:
        return _fail(prep.reason, tele, t0)
    c_reach, c_open, carry, plans = prep.c_reach, prep.c_open, prep.carry, prep.plans
    last = ""
    for pp in plans[:MAX_FAMILIES]:
        fam = pp.family
        c_carry = carry(fam.grasp.held)
        mt = connect(net, c_carry, fam.lifts[:, -1], pp.lowers[:, 0], budget)
        tele["transport"] = mt.telemetry
        if not mt.ok:
            last = f"no {primitive} transport path for {grip} to target {goal}: {mt.reason}"
            continue
        i, j = mt.start_index, mt.goal_index
        mr = connect(net, c_reach, q0, fam.approaches[i, :1], budget)
        tele["reach"] = mr.telemetry
        if not mr.ok:
            last = f"no path from the start to the pre-grasp for {grip}: {mr.reason}"
            continue
        reach = shortcut(mr.path, c_reach, seed=budget.seed)
        transport = shortcut(mt.path, c_carry, seed=budget.seed)
        phases = {
            "reach": Phase(reach, c_reach),
            "approach": Phase(fam.approaches[i], c_open),
            "lift": Phase(fam.lifts[i], c_carry),
            "transport": Phase(transport, c_carry),
            "lower": Phase(pp.lowers[j], c_carry),
            "retreat": Phase(pp.retreats[j], c_open),
        }
        traj = _timed(model, phases, grip)
        tele.update(wavefront_reach=mt.telemetry.get("wavefront_reach", 0),
                    path_nodes=int(len(mt.path)), path_len=path_length(transport),
                    act_path_len=float(sum(path_length(p.path) for p in phases.values())),
                    duration_s=traj.duration, network_size=mt.telemetry.get("network_size", net.size))
        tele["plan_ms"] = 1e3 * (time.perf_counter() - t0)
        return PlanResult(True, "ok", traj, tele, phases)
    return _fail(last, tele, t0)


def _timed(model: RobotModel, phases: dict[str, Phase], grip: str) -> Trajectory:
    qs, times, segments = [], [0.0], []
    t = 0.0
    close_at = open_at = 0.0

    def add(path: np.ndarray, name: str) -> None:
        nonlocal t
        first = len(qs) - 1 if qs else 0
        if not qs:
            qs.append(path[0])
        for d, q in zip(segment_durations(path, model.max_speed), path[1:]):
            t += float(d)
            qs.append(q)
            times.append(t)
        segments.append(Segment(name, first, len(qs) - 1))

    def dwell(seconds: float, name: str) -> float:
        nonlocal t
        at = t
        t += seconds
        qs.append(qs[-1])
        times.append(t)
        segments.append(Segment(name, len(qs) - 2, len(qs) - 1))
        return at

    add(phases["reach"].path, "reach")
    add(phases["approach"].path, "approach")
    close_at = dwell(CLOSE_S, "close")
    add(phases["lift"].path, "lift")
    add(phases["transport"].path, "transport")
    add(phases["lower"].path, "lower")
    open_at = dwell(OPEN_S, "open")
    add(phases["retreat"].path, "retreat")
    return Trajectory(np.array(times), np.array(qs), segments, grip, close_at, CLOSE_S, open_at, OPEN_S)
