"""Numerical inverse kinematics: damped least squares from many seeds at once, within the joint limits.

`solve` drives every (target, seed) pair towards its flange pose and keeps the converged ones, so a
Cartesian goal with a *set* of admissible hand orientations yields a *set* of goal postures (MODEL.md
section 5: P_G1 at the object, P_G2 and P_G3 at the targets). Tolerances (why): 0.2 mm and 0.01 rad
(0.6 deg): the FG palm clears the table by 5.5 mm, the collision margin takes 5 mm of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from planner.kinematics import fk, jacobian
from planner.robot import RobotModel

DEG = math.pi / 180.0


@dataclass(frozen=True)
class IKParams:
    # 80 (was 120): over the acts of the default scene and campaign worlds 0..14 of seed 7 (PG + AT high,
    # FG + BT low, FG + AT high; 48 acts, ~150,000 (pose, seed) rows, issue 15) the latest row to converge
    # did at iteration 50, most by 25; the rows still iterating after that never converge (stalled at a
    # joint limit or stepping 0.25 rad back and forth) and were 70-85 % of the solver's work. 80 keeps
    # 1.6 x the latest seen; a row converging later is lost (tests/planner/test_act_golden.py: none is).
    iterations: int = 80
    damping: float = 0.02  # lambda of the damped pseudo-inverse (m)
    max_step: float = 0.25  # rad per iteration per joint
    pos_tol: float = 2e-4  # m
    rot_tol: float = 1e-2  # rad
    duplicate: float = 0.05  # solutions closer than this (rad, Euclidean) are one


def seeds_for(position: np.ndarray) -> np.ndarray:
    """Deterministic seeds (S, 6) for a target at `position`: the base turned towards it, elbow-up arm
    shapes, three forearm rolls and both wrist bends."""
    azimuth = math.atan2(position[1], position[0])
    grid = []
    for a2 in (-60.0, 0.0):
        for a3 in (30.0, 100.0):
            for a4 in (-90.0, 0.0, 90.0):
                for a5 in (-60.0, 60.0):
                    grid.append((-azimuth / DEG, a2, a3, a4, a5, 0.0))
    return np.array(grid) * DEG


def solve(model: RobotModel, targets: np.ndarray, seeds: np.ndarray,
          params: IKParams = IKParams(), paired: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Postures for flange poses `targets` (P, 4, 4) from `seeds` (S, 6).

    Returns (q (P*S, 6), converged (P*S,) bool); row p*S + s solves target p from seed s. With
    `paired`, S == P and row p solves target p from seed p only.
    """
    p, s = targets.shape[0], seeds.shape[0]
    if paired:
        tgt, q = np.asarray(targets, float), np.array(seeds, float)
    else:
        tgt = np.repeat(targets, s, axis=0)
        q = np.tile(seeds, (p, 1)).astype(float)
    lo, hi = model.lower, model.upper
    lam2 = params.damping ** 2
    done = np.zeros(len(q), dtype=bool)
    live = np.arange(len(q))  # the rows still iterating, compacted as rows converge
    qa, tg = q.copy(), tgt
    for _ in range(params.iterations):
        if not live.size:
            break
        frames = fk(model, qa)
        pose = frames[:, -1]
        e_p = tg[:, :3, 3] - pose[:, :3, 3]
        e_r = rotvec(tg[:, :3, :3] @ np.swapaxes(pose[:, :3, :3], 1, 2))
        ok = (np.linalg.norm(e_p, axis=1) < params.pos_tol) & (np.linalg.norm(e_r, axis=1) < params.rot_tol)
        if ok.any():  # converged rows keep their posture and leave the batch
            done[live[ok]] = True
            q[live[ok]] = qa[ok]
            go = ~ok
            live, qa, tg, frames, pose = live[go], qa[go], tg[go], frames[go], pose[go]
            e_p, e_r = e_p[go], e_r[go]
            if not live.size:
                break
        err = np.concatenate([e_p, e_r], axis=1)
        jac = jacobian(model, frames, pose[:, :3, 3])
        jjt = jac @ np.swapaxes(jac, 1, 2) + lam2 * np.eye(6)
        dq = np.einsum("mji,mj->mi", jac, np.linalg.solve(jjt, err[..., None])[..., 0])
        dq = np.clip(dq, -params.max_step, params.max_step)
        qa = np.clip(qa + dq, lo, hi)
    q[live] = qa
    return q, done


def rotvec(m: np.ndarray) -> np.ndarray:
    """Rotation vectors (M, 3) of rotation matrices (M, 3, 3): what scipy's
    Rotation.from_matrix(m).as_rotvec() gives for proper rotations (Markley's quaternion from the largest of
    the trace and the diagonal, w >= 0, angle 2 atan2(|v|, w), Taylor series below 1e-3 rad), without
    its per-call orthogonality test and object (that was a quarter of every IK iteration)."""
    m = np.asarray(m, float)
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    choice = np.argmax(np.stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2], tr], axis=1), axis=1)
    s10, s20, s21 = m[:, 1, 0] + m[:, 0, 1], m[:, 2, 0] + m[:, 0, 2], m[:, 2, 1] + m[:, 1, 2]
    d21, d02, d10 = m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]
    cases = np.stack([
        np.stack([1 - tr + 2 * m[:, 0, 0], s10, s20, d21], axis=1),
        np.stack([s10, 1 - tr + 2 * m[:, 1, 1], s21, d02], axis=1),
        np.stack([s20, s21, 1 - tr + 2 * m[:, 2, 2], d10], axis=1),
        np.stack([d21, d02, d10, 1 + tr], axis=1),
    ], axis=1)  # (M, 4 cases, x y z w)
    quat = cases[np.arange(len(m)), choice]
    quat = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    quat = np.where(quat[:, 3:] < 0, -quat, quat)
    angle = 2 * np.arctan2(np.linalg.norm(quat[:, :3], axis=1), quat[:, 3])[:, None]
    small = angle <= 1e-3
    a2 = angle ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(small, 2 + a2 / 12 + 7 * a2 ** 2 / 2880, angle / np.sin(angle / 2.0))
    return scale * quat[:, :3]


def unique(q: np.ndarray, tol: float) -> np.ndarray:
    """Greedy de-duplication: keep a posture unless one already kept is within `tol` (rad)."""
    kept: list[np.ndarray] = []
    for row in q:
        if all(np.linalg.norm(row - k) > tol for k in kept):
            kept.append(row)
    return np.array(kept).reshape(-1, q.shape[1])
