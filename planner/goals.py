"""Goal posture sets from inverse kinematics (MODEL.md section 5: P_G1 at X1, P_G2 / P_G3 at targets).

`grasp_candidates` gives, for each sampled hand orientation of a grip at the object, the hold (where the
object will sit in the hand) and the valid grasp postures; `place_set` gives the valid postures that
put a held object on a target; `offset_paths` follows a grasp or place posture along a straight
Cartesian offset (pre-grasp, lift, pre-place, retreat) by IK seeded at that posture, so each pair is
joined by a short, checked straight joint segment.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from planner.constraint import Constraint
from planner.grasp import Hold, flange_pose, flange_rotations, hold
from planner.ik import IKParams, seeds_for, solve, unique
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
    q, ok = solve(model, poses[order], seeds, params)
    s = len(seeds)
    sets = [unique(q[p * s:(p + 1) * s][ok[p * s:(p + 1) * s]], params.duplicate) for p in range(len(order))]
    return [sets[where[int(first[b])]] for b in np.ravel(back)]


def posture_sets(model: RobotModel, grip: str, center: np.ndarray, holds: list[Hold], rots: np.ndarray,
                 constraint_for, params: IKParams = IKParams()) -> list[PostureSet]:
    """For each orientation rots[i] with holds[i]: IK to put the object centre at `center`, then keep
    the postures valid under constraint_for(hold)."""
    poses = np.array([flange_pose(center, r, h) for r, h in zip(rots, holds)])
    sols = _flange_sets(model, poses, seeds_for(center), params)
    out = []
    for r, h, qs in zip(rots, holds, sols):
        c: Constraint = constraint_for(h)
        if len(qs):
            ok = c.valid(qs)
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
    q = np.atleast_2d(q)
    n = max(1, int(np.ceil(max((np.linalg.norm(o) for o in np.atleast_2d(offset)), default=0.0) / step)))
    out = np.empty((len(q), n + 1, q.shape[1]))
    out[:, 0] = q
    ok = np.ones(len(q), bool)
    if len(q) == 0:
        return out, ok
    base = fk(model, q)[:, -1]
    for i in range(1, n + 1):
        poses = base.copy()
        poses[:, :3, 3] += offset * (i / n)
        qi, oki = solve(model, poses, out[:, i - 1], params, paired=True)
        out[:, i] = qi
        ok &= oki & (np.abs(qi - out[:, i - 1]).max(axis=1) < 0.3)  # no jump to another IK branch
    return out, ok


def summary(rejected: Counter) -> str:
    return rejected.most_common(1)[0][0] if rejected else "no inverse kinematics solution"
