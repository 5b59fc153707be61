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
from scipy.spatial.transform import Rotation

from planner.kinematics import fk, jacobian
from planner.robot import RobotModel

DEG = math.pi / 180.0


@dataclass(frozen=True)
class IKParams:
    iterations: int = 120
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
    for _ in range(params.iterations):
        act = ~done
        if not act.any():
            break
        qa = q[act]
        frames = fk(model, qa)
        pose = frames[:, -1]
        e_p = tgt[act, :3, 3] - pose[:, :3, 3]
        e_r = Rotation.from_matrix(tgt[act, :3, :3] @ np.swapaxes(pose[:, :3, :3], 1, 2)).as_rotvec()
        ok = (np.linalg.norm(e_p, axis=1) < params.pos_tol) & (np.linalg.norm(e_r, axis=1) < params.rot_tol)
        idx = np.nonzero(act)[0]
        done[idx[ok]] = True
        err = np.concatenate([e_p, e_r], axis=1)
        jac = jacobian(model, frames, pose[:, :3, 3])
        jjt = jac @ np.swapaxes(jac, 1, 2) + lam2 * np.eye(6)
        dq = np.einsum("mji,mj->mi", jac, np.linalg.solve(jjt, err[..., None])[..., 0])
        dq = np.clip(dq, -params.max_step, params.max_step)
        dq[ok] = 0.0
        q[act] = np.clip(qa + dq, lo, hi)
    return q, done


def unique(q: np.ndarray, tol: float) -> np.ndarray:
    """Greedy de-duplication: keep a posture unless one already kept is within `tol` (rad)."""
    kept: list[np.ndarray] = []
    for row in q:
        if all(np.linalg.norm(row - k) > tol for k in kept):
            kept.append(row)
    return np.array(kept).reshape(-1, q.shape[1])
