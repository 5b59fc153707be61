"""Goal posture sets from inverse kinematics (MODEL.md section 5: P_G1 at X1, P_G2 / P_G3 at targets).

`posture_sets` gives, for each sampled hand orientation of a grip at the object or a target, the hold
(where the object will sit in the hand) and the valid postures (planner.ik.closed_form where the arm
has a spherical wrist, else the iterative planner.ik.solve); `offset_paths` follows a grasp or place posture along a straight
Cartesian offset (pre-grasp, lift, pre-place, retreat) by IK seeded at that posture, so each pair is
joined by a short, checked straight joint segment.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from planner.constraint import Constraint, valid_each
from planner.grasp import Hold, flange_pose, flange_rotations, hold
from planner.ik import IKParams, closed_form, seeds_for, solve, spherical_wrist, unique
from planner.kinematics import fk
from planner.robot import RobotModel


@dataclass
class PostureSet:
    """Valid postures (P, 6) for one hand orientation, with why the others were rejected (`rejected`,
    worked out from the first 8 rejected postures when first asked for: only a failure's reason needs it)."""

    q: np.ndarray
    rot_f: np.ndarray
    held: Hold
    solved: int  # IK solutions found (before the validity test)
    rejected_q: np.ndarray  # (R <= 8, 6) the first rejected postures
    constraint: Constraint | None = None

    @cached_property
    def rejected(self) -> Counter:
        return Counter(self.constraint.whys(self.rejected_q)) if len(self.rejected_q) else Counter()


def _flange_sets(model: RobotModel, poses: np.ndarray, seeds: np.ndarray, params: IKParams):
    """The de-duplicated converged postures for each flange pose (P, 4, 4) from `seeds`; a pose that
    occurs more than once (two hand orientations holding the object the same way ask for the same
    flange poses at the place) is solved once: the IK rows are independent, so its set is the same."""
    poses = np.asarray(poses, float)
    _, first, back = np.unique(poses.reshape(len(poses), -1), axis=0, return_index=True, return_inverse=True)
    order = np.sort(first)  # the distinct poses in their first order
    where = {int(i): n for n, i in enumerate(order)}
    sets = _solved(model, poses[order], seeds, params)
    return [sets[where[int(first[b])]] for b in np.ravel(back)]


def _solved(model: RobotModel, poses: np.ndarray, seeds: np.ndarray, params: IKParams) -> list[np.ndarray]:
    """The de-duplicated postures of each pose (P, 4, 4). With a spherical wrist: the closed form's two
    front, elbow-up branches (A1 towards the target, A5 either sign; every angle its value nearest 0
    within the limits), exact. Why those two: they are the arm shapes the iterative solver's seeds
    stand for (`seeds_for`: the base turned towards the target, elbow up; over the default scene and
    campaign worlds 0..2 of seed 1 every posture it converged to was one of them, up to a turn of A4 or
    A6), so the goal sets keep the arm shapes they had; the other six branches (reaching over the
    shoulder or elbow down) would add goals the planner never used and the checks they cost. A pose
    at the wrist singularity, and an arm without a spherical wrist, get the iterative solver's set."""
    wrist = spherical_wrist(model) if params.closed_form else None
    todo = np.arange(len(poses))
    sets: list = [None] * len(poses)
    if wrist is not None:
        q, ok, singular = closed_form(model, wrist, poses, front_only=True)
        for p in np.nonzero(~singular)[0]:
            sets[p] = unique(q[p][ok[p]], params.duplicate)
        todo = np.nonzero(singular)[0]
    if len(todo):
        q, ok = solve(model, poses[todo], seeds, params)
        s = len(seeds)
        for n, p in enumerate(todo):
            sets[p] = unique(q[n * s:(n + 1) * s][ok[n * s:(n + 1) * s]], params.duplicate)
    return sets


def posture_sets(model: RobotModel, grip: str, center: np.ndarray, holds: list[Hold], rots: np.ndarray,
                 constraint_for, params: IKParams = IKParams()) -> list[PostureSet]:
    """For each orientation rots[i] with holds[i]: IK to put the object centre at `center`, then keep
    the postures valid under constraint_for(hold)."""
    poses = np.array([flange_pose(center, r, h) for r, h in zip(rots, holds)])
    sols = _flange_sets(model, poses, seeds_for(center), params)
    cs: list[Constraint] = [constraint_for(h) for h in holds]
    oks = valid_each(cs, sols)  # every orientation's postures in one test where the holds allow
    out = []
    for r, h, qs, c, ok in zip(rots, holds, sols, cs, oks):
        if len(qs):
            out.append(PostureSet(qs[ok], r, h, len(qs), qs[~ok][:8], c))
        else:
            out.append(PostureSet(qs, r, h, 0, qs, c))
    return out


def grasp_holds(model: RobotModel, grip: str, center: np.ndarray, size: np.ndarray) -> tuple[np.ndarray, list[Hold]]:
    rots = flange_rotations(model, grip, center)
    return rots, [hold(model, grip, size, r) for r in rots]


def offset_paths(model: RobotModel, q: np.ndarray, offset: np.ndarray, step: float = 0.01,
                 params: IKParams = IKParams()) -> tuple[np.ndarray, np.ndarray]:
    """Straight Cartesian moves of the flange from postures q (P, 6) by `offset` (3,) m, or one offset
    per posture (P, 3) of one length (one batched IK per step for them all), orientation kept: IK at
    poses `step` m apart, each seeded at the previous one, so the joint path follows the line (a
    joint-space straight segment between the ends could dip by centimetres).
    Returns (paths (P, n + 1, 6) starting at q, ok (P,))."""
    return offset_paths_each(model, [(q, offset)], step, params)[0]


def offset_paths_each(model: RobotModel, jobs: list[tuple[np.ndarray, np.ndarray]], step: float = 0.01,
                      params: IKParams = IKParams()) -> list[tuple[np.ndarray, np.ndarray]]:
    """`[offset_paths(model, q, offset) for q, offset in jobs]` with one batched IK per step for every
    job that still has that step (the retreat's 6 and the lift's 3 steps: 6 IK calls, not 9). The IK
    rows are independent (planner.ik.solve: each row converges, then leaves the batch), so each path
    is bit for bit the one its own call gives (tests/planner/test_speed.py)."""
    qs = [np.atleast_2d(q) for q, _ in jobs]
    ns = [max(1, int(np.ceil(max((np.linalg.norm(o) for o in np.atleast_2d(off)), default=0.0) / step)))
          for _, off in jobs]
    outs = [np.empty((len(q), n + 1, q.shape[1])) for q, n in zip(qs, ns)]
    oks = [np.ones(len(q), bool) for q in qs]
    for q, out in zip(qs, outs):
        out[:, 0] = q
    live = [g for g, q in enumerate(qs) if len(q)]
    if not live:
        return list(zip(outs, oks))
    sizes = [len(qs[g]) for g in live]
    bases = np.split(fk(model, np.concatenate([qs[g] for g in live]))[:, -1], np.cumsum(sizes)[:-1])
    base_of = dict(zip(live, bases))
    for i in range(1, max(ns[g] for g in live) + 1):
        todo = [g for g in live if ns[g] >= i]
        poses = []
        for g in todo:
            p = base_of[g].copy()
            p[:, :3, 3] += jobs[g][1] * (i / ns[g])
            poses.append(p)
        prev = np.concatenate([outs[g][:, i - 1] for g in todo])
        qi, oki = solve(model, np.concatenate(poses), prev, params, paired=True)
        a = 0
        for g in todo:
            z = slice(a, a + len(qs[g]))
            a = z.stop
            outs[g][:, i] = qi[z]
            oks[g] &= oki[z] & (np.abs(qi[z] - outs[g][:, i - 1]).max(axis=1) < 0.3)  # no jump to another IK branch
    return list(zip(outs, oks))


def summary(rejected: Counter) -> str:
    return rejected.most_common(1)[0][0] if rejected else "no inverse kinematics solution"
