"""Inverse kinematics for the twin's own scripted motions (tests, benchmark): a frame of the hand onto a pose.

The planner has its own kinematics (planner/); this is the twin's check that a grasp is physically
sound, using SAPIEN's Pinocchio model of the same URDF (closed-loop IK, no collision checking).

Errors: `IKError` (a RuntimeError) when no posture within the joint limits reaches the pose.
"""

from __future__ import annotations

import numpy as np
import sapien

from twin.robot import HOME, Robot


class IKError(RuntimeError):
    """No arm posture reaches the requested pose."""


def _wrap_into_limits(q: np.ndarray, ref: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Shift each angle by whole turns to the equivalent closest to `ref` that lies within the limits."""
    out = q.copy()
    for i in range(len(q)):
        candidates = [q[i] + k * 2 * np.pi for k in (-2, -1, 0, 1, 2)]
        inside = [c for c in candidates if lower[i] - 1e-6 <= c <= upper[i] + 1e-6]
        if inside:
            out[i] = min(inside, key=lambda c: abs(c - ref[i]))
    return out


def solve(robot: Robot, frame: str, pose: np.ndarray, seed_q=None, tol: float = 1e-4) -> np.ndarray:
    """Arm joints A1..A6 (rad) that put link `frame` at `pose` (4x4, world = robot base frame).

    The hand joints stay as they are. The search starts at `seed_q` (6,; default the current arm), then
    at HOME and its wrist-flipped variants; of the solutions within the joint limits the one closest
    to `seed_q` wins, so consecutive waypoints give a continuous path.
    """
    pose = np.asarray(pose, float)
    if pose.shape != (4, 4):
        raise IKError(f"pose: expected a 4x4 matrix, got shape {pose.shape}")
    model = robot.pinocchio()
    links = [link.name for link in robot.articulation.get_links()]
    if frame not in links:
        raise IKError(f"frame: no link named {frame!r}")
    q_now = robot.q
    ref = q_now[:6] if seed_q is None else np.asarray(seed_q, float)
    seeds = [ref] + [HOME + d for d in np.deg2rad([[0, 0, 0, 0, 0, 0], [0, 0, 0, 90, 0, 0], [0, 0, 0, -90, 0, 0],
                                                    [0, 0, 0, 0, 0, 90], [0, 0, 0, 0, 0, -90], [0, 20, -20, 0, -60, 0]])]
    mask = np.zeros(len(q_now), dtype=np.int32)
    mask[robot.index[:6]] = 1
    best, err_best = None, np.inf
    for seed in seeds:
        q0 = q_now.copy()
        q0[:6] = seed
        q, ok, err = model.compute_inverse_kinematics(links.index(frame), sapien.Pose(pose), robot.theirs(q0), mask,
                                                      eps=tol, max_iterations=1000, dt=0.1, damp=1e-6)
        err_best = min(err_best, float(np.linalg.norm(err)))
        if not ok:
            continue
        arm = _wrap_into_limits(robot.ours(q)[:6], ref, robot.lower[:6], robot.upper[:6])
        if np.all(arm >= robot.lower[:6] - 1e-6) and np.all(arm <= robot.upper[:6] + 1e-6):
            if best is None or np.abs(arm - ref).max() < np.abs(best - ref).max():
                best = arm
            if seed is ref:
                break  # a solution next to the seed: the path stays continuous
    if best is None:
        raise IKError(f"{frame}: no arm posture reaches position {pose[:3, 3].round(3)} (error {err_best:.2g})")
    return best
