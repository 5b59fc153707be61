"""Following a Cartesian path of the held object's centre by inverse kinematics: the via-point imitator's arm.

The via-point / trajectory-matching imitator (MODEL.md section 6) has no posture network, no obstacle
model and no goal: it maps each via point of a seen path to a posture by IK and moves through them. Here
a path is three parts of object-centre via points (m, world): the approach to the grasp, the carried path
from the grasp to the release, the withdrawal. The hand keeps one flange orientation of the copied grip
along the whole path (the demonstrator's hand keeps its orientation while it carries, twin.demo_plan);
each via point is solved seeded at its neighbour's posture (no jump to another IK branch: a step over
MAX_STEP rad fails the orientation), the approach backwards from the grasp. Of the grip's orientations
and grasp postures, the one whose pre-grasp posture is nearest HOME (joint space) and that follows every
via point wins. Nothing is checked for collisions: the copy is blind by design, the twin's physics
judges it. `follow_act` returns a FollowResult: the timed waypoints, or why the path has no IK.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.act import CLOSE_S, OPEN_S, Trajectory
from planner.grasp import flange_pose, flange_rotations, hold
from planner.ik import IKParams, seeds_for, solve, unique
from planner.robot import RobotModel
from planner.trajectory import segment_durations

MAX_STEP = 0.5  # rad: a larger joint change between neighbouring via points is another IK branch
CLEARANCE = 0.015  # m: bridge parts grown by this rank the ways to follow a path by how near they pass; the
# model's 5 mm margin was not enough for the physical fingers (a ring fingertip touched the deck's back edge
# placing on a shifted high target, campaign seed 1 world 0)


@dataclass
class FollowResult:
    ok: bool
    reason: str
    trajectory: Trajectory | None = None


def _chain(model: RobotModel, q0: np.ndarray, poses: np.ndarray, params: IKParams) -> np.ndarray | None:
    """Postures (len(poses), 6) solving `poses` in order, each seeded at the previous (q0 first)."""
    out, q = [], q0
    for pose in poses:
        qs, ok = solve(model, pose[None], q[None], params, paired=True)
        if not ok[0] or np.abs(qs[0] - q).max() > MAX_STEP:
            return None
        q = qs[0]
        out.append(q)
    return np.array(out).reshape(-1, model.dof)


def follow_act(model: RobotModel, grip: str, size, approach: np.ndarray, carried: np.ndarray,
               withdraw: np.ndarray, start: np.ndarray, scene=None, params: IKParams = IKParams()) -> FollowResult:
    """IK for the object-centre path (approach (A, 3) ending before the grasp, carried (C >= 2, 3) from the
    grasp to the release, withdraw (W, 3)) with `grip`, from posture `start`; timed like the planner's acts
    (each segment rest-to-rest, no joint above its share of rated speed), the hand closing at the grasp
    and opening at the release. With `scene` (planner.collision.Scene) the copy knows its own body: of the
    ways to follow the path it takes one with the fewest via-point postures in collision (none where one
    exists), then the fewest within CLEARANCE of the bridge, but it follows the path whatever those counts
    are: the path itself is never changed."""
    carried = np.asarray(carried, float).reshape(-1, 3)
    approach = np.asarray(approach, float).reshape(-1, 3)
    withdraw = np.asarray(withdraw, float).reshape(-1, 3)
    if len(carried) < 2:
        return FollowResult(False, "the carried path has fewer than 2 via points")
    grasp = carried[0]
    best, best_cost, solved = None, np.inf, 0
    near = None if scene is None else _grown(scene, CLEARANCE)
    for rot in flange_rotations(model, grip, grasp):
        held = hold(model, grip, size, rot)

        def poses(points, rot=rot, held=held):
            return np.array([flange_pose(p, rot, held) for p in points]).reshape(-1, 4, 4)

        qs, ok = solve(model, poses(grasp[None]), seeds_for(grasp), params)
        for q_grasp in unique(qs[ok], params.duplicate):
            solved += 1
            before = _chain(model, q_grasp, poses(approach[::-1]), params)
            carry = _chain(model, q_grasp, poses(carried[1:]), params)
            after = None if carry is None else _chain(model, carry[-1] if len(carry) else q_grasp,
                                                      poses(withdraw), params)
            if before is None or carry is None or after is None:
                continue
            path = np.concatenate([before[::-1], q_grasp[None], carry, after])
            cost = float(np.linalg.norm(path[0] - start))
            if scene is not None:
                i, j = len(before), len(before) + len(carry)
                cost += 100.0 * _collisions(model, scene, held, path, i, j) + 10.0 * _collisions(model, near, held,
                                                                                               path, i, j)
            if cost < best_cost:
                best, best_cost = (path, len(before), len(before) + len(carry)), cost
    if best is None:
        why = "no IK solution at the grasp" if solved == 0 else "the path leaves the arm's reach or flips its IK branch"
        return FollowResult(False, f"no inverse kinematics along the copied {grip} path: {why}")
    path, i_grasp, i_release = best
    return FollowResult(True, "ok", _timed(model, np.asarray(start, float), path, i_grasp, i_release, grip))


def _grown(scene, pad: float):
    """`scene` with its bar and pillars grown by `pad` m on every side (the table and targets as they are:
    the copy must touch those at the grasp and the place)."""
    from dataclasses import replace

    grow = np.array([[pad if k in ("bar", "pillar") else 0.0] for k in scene.kinds])
    return replace(scene, lo=scene.lo - grow, hi=scene.hi + grow)


def _collisions(model: RobotModel, scene, held, path: np.ndarray, i_grasp: int, i_release: int) -> int:
    """How many postures of `path` put the arm, hand or held object into the scene."""
    from planner.constraint import Constraint

    def count(c: Constraint, qs: np.ndarray) -> int:
        return int((~c.valid(qs)).sum()) if len(qs) else 0

    open_hand = Constraint(model, scene, "open", None)
    carrying = Constraint(model, scene, "closed", held)
    # the grasp and the release postures touch the object and the target by design: not counted
    return (count(open_hand, path[:i_grasp]) + count(carrying, path[i_grasp + 1:i_release])
            + count(open_hand, path[i_release + 1:]))


def _timed(model: RobotModel, start: np.ndarray, path: np.ndarray, i_grasp: int, i_release: int,
           grip: str) -> Trajectory:
    """start -> path[0] (a straight joint move), the approach, a CLOSE_S dwell at path[i_grasp], the
    carried part, an OPEN_S dwell at path[i_release], the withdrawal."""
    qs = [start, *path[:i_grasp + 1]]
    qs += [path[i_grasp], *path[i_grasp + 1:i_release + 1], path[i_release], *path[i_release + 1:]]
    qs = np.array(qs)
    d = segment_durations(qs, model.max_speed)
    close_seg, open_seg = i_grasp + 1, i_release + 2  # indices of the dwell segments in qs
    d[close_seg], d[open_seg] = CLOSE_S, OPEN_S
    times = np.concatenate([[0.0], np.cumsum(d)])
    segments = [("reach", 0, 1), ("approach", 1, close_seg), ("close", close_seg, close_seg + 1),
                ("carry", close_seg + 1, open_seg), ("open", open_seg, open_seg + 1),
                ("withdraw", open_seg + 1, len(qs) - 1)]
    return Trajectory(times, qs, segments, grip, float(times[close_seg]), CLOSE_S, float(times[open_seg]), OPEN_S)
