"""Inverse kinematics within the joint limits: closed form for the spherical wrist, damped least squares.

A Cartesian goal with a *set* of admissible hand orientations yields a *set* of goal postures (MODEL.md
section 5: P_G1 at the object, P_G2 and P_G3 at the targets).
- `closed_form`: the KUKA arm's axes A4, A5 and A6 meet in one point (`spherical_wrist` checks the
  model), so every posture of a flange pose is exact and found without iterating: the wrist centre
  gives A1 to A3, the wrist's rotation A4 to A6; up to 8 branches (A1 towards the wrist or turned
  away, elbow up or down, A5 positive or negative). The goal sets (planner.goals) use it (issue 15:
  the act in 300 ms; it was about 40 % of an act).
- `solve` drives every (target, seed) pair towards its flange pose and keeps the converged ones: the
  straight Cartesian offsets (planner.goals.offset_paths, seeded at the previous posture), the
  via-point imitator, an arm without a spherical wrist and the wrist singularity (A5 = 0). Tolerances
  (why): 0.2 mm and 0.01 rad (0.6 deg): the FG palm clears the table by 5.5 mm, the collision margin
  takes 5 mm of it.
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
    closed_form: bool = True  # goal sets from `closed_form` where the arm has a spherical wrist (else `solve`)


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


@dataclass(frozen=True)
class Wrist:
    """The arm's lengths when it has the KUKA structure the closed form needs (`spherical_wrist`): A1
    about -z at height `z0`; A2, A3 about y, `a1` and `a2` along x; the wrist centre (A4, A5 and A6's
    axes meet there) at (`b`, 0, `c`) in frame 3; the flange `d6` along A6's axis from it."""

    z0: float
    a1: float
    a2: float
    b: float
    c: float
    d6: float


_AXES = ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0))


def spherical_wrist(model: RobotModel) -> Wrist | None:
    """The closed form's lengths when the model's joints have its structure (the axes above, A2 and A3
    offsets in the arm's plane, A5 and A6 on A4's axis: a spherical wrist), else None (then only the
    iterative `solve` applies)."""
    j = model.joints
    if len(j) != 6 or any(not np.allclose(jt.axis, ax, atol=1e-12) for jt, ax in zip(j, _AXES)):
        return None
    o = [np.asarray(jt.origin, float) for jt in j]
    zero = (o[0][:2], o[1][1:], o[2][1:], o[3][1:2], o[4][1:], o[5][1:])
    if any(np.any(np.abs(z) > 1e-12) for z in zero):
        return None
    return Wrist(float(o[0][2]), float(o[1][0]), float(o[2][0]), float(o[3][0] + o[4][0]), float(o[3][2]),
                 float(o[5][0]))


def _wrap_into(q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each angle as its 2 pi multiple nearest 0 (the principal value in [-pi, pi]) when that is within
    the limits, else the one within them nearest 0 (e.g. A2 at -185 deg); ok where one exists."""
    q = np.arctan2(np.sin(q), np.cos(q))
    out = q.copy()
    ok = (q >= lo) & (q <= hi)
    for k in (1.0, -1.0):
        shifted = q + k * 2 * math.pi
        use = ~ok & (shifted >= lo) & (shifted <= hi)
        out = np.where(use, shifted, out)
        ok |= use
    return out, ok


def closed_form(model: RobotModel, wrist: Wrist, targets: np.ndarray, singular: float = 1e-6,
                front_only: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every exact posture for flange poses `targets` (P, 4, 4) of an arm with a spherical wrist: the
    wrist centre (the flange pose less `d6` along the tool axis) fixes A1 (towards it or turned away),
    A3 (elbow up or down: the law of cosines) and A2; the wrist's rotation is X-Y-X Euler angles
    (-A4, A5, -A6), two of them (A5 and -A5). Returns (q (P, 8, 6), ok (P, 8) within the joint limits,
    singular (P,) a pose some branch of which has |sin A5| < `singular` (A4 and A6 then turn
    together: a continuum, left to the iterative `solve`)). Each angle is taken as in `_wrap_into`."""
    t = np.asarray(targets, float)
    p = len(t)
    rot, pos = t[:, :3, :3], t[:, :3, 3]
    w = pos - wrist.d6 * rot[:, :, 0]
    v = w - np.array([0.0, 0.0, wrist.z0])
    r = np.hypot(v[:, 0], v[:, 1])
    q1f = np.arctan2(-v[:, 1], v[:, 0])
    big_l = math.hypot(wrist.b, wrist.c)
    phi = math.atan2(wrist.c, wrist.b)
    nb = 2 if front_only else 8
    q = np.zeros((p, nb, 6))
    ok = np.ones((p, nb), bool)
    sing = np.zeros(p, bool)
    n = 0
    for back in ((False,) if front_only else (False, True)):
        q1 = q1f + math.pi if back else q1f
        ux = (-r if back else r) - wrist.a1  # the wrist centre in frame 1's x-z plane, from A2's axis
        uz = v[:, 2]
        cos3 = (ux ** 2 + uz ** 2 - wrist.a2 ** 2 - big_l ** 2) / (2 * wrist.a2 * big_l)
        reach = np.abs(cos3) <= 1.0
        e = np.arccos(np.clip(cos3, -1.0, 1.0))
        for elbow in ((1.0,) if front_only else (1.0, -1.0)):
            q3 = phi + elbow * e
            sx = wrist.a2 + big_l * np.cos(q3 - phi)
            sz = -big_l * np.sin(q3 - phi)
            q2 = np.arctan2(sz, sx) - np.arctan2(uz, ux)
            r3 = _rz(-q1) @ _ry(q2 + q3)
            m = np.swapaxes(r3, 1, 2) @ rot  # = Rx(-A4) Ry(A5) Rx(-A6)
            s5 = np.hypot(m[:, 1, 0], m[:, 2, 0])
            sing |= reach & (s5 < singular)
            for flip in (1.0, -1.0):
                q5 = np.arctan2(flip * s5, m[:, 0, 0])
                alpha = np.arctan2(flip * m[:, 1, 0], -flip * m[:, 2, 0])
                gamma = np.arctan2(flip * m[:, 0, 1], flip * m[:, 0, 2])
                q[:, n] = np.stack([q1, q2, q3, -alpha, q5, -gamma], axis=1)
                ok[:, n] = reach
                n += 1
    q, within = _wrap_into(q, model.lower, model.upper)
    return q, ok & within.all(axis=2), sing


def _rz(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    z, one = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, one], -1)], -2)


def _ry(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    z, one = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, one, z], -1), np.stack([-s, z, c], -1)], -2)
