"""Inverse kinematics for the twin's own scripted motions (tests, benchmark): a frame of the hand onto a pose.

The planner has its own kinematics (planner/); this is the twin's check that a grasp is physically
sound, using SAPIEN's Pinocchio model of the same URDF (closed-loop IK, no collision checking).

Errors: `IKError` (a RuntimeError) when no posture within the joint limits reaches the pose.
"""

from __future__ import annotations

import numpy as np
import sapien

from twin.robot import Robot


class IKError(RuntimeError):
    """No arm posture reaches the requested pose."""


def solve(robot: Robot, frame: str, pose: np.ndarray, seed_q=None, tol: float = 1e-4) -> np.ndarray:
    """Arm joints A1..A6 (rad) that put link `frame` at `pose` (4x4, world = robot base frame).

    The hand joints stay as they are; `seed_q` (6,) starts the search (default: the current arm).
    """
    pose = np.asarray(pose, float)
    if pose.shape != (4, 4):
        raise IKError(f"pose: expected a 4x4 matrix, got shape {pose.shape}")
    model = robot.pinocchio()
    links = [link.name for link in robot.articulation.get_links()]
    q0 = robot.q.copy()
    if seed_q is not None:
        q0[:6] = seed_q
    full = robot.theirs(q0)
    mask = np.zeros(len(full), dtype=np.int32)
    mask[robot.index[:6]] = 1
    q, ok, err = model.compute_inverse_kinematics(links.index(frame), sapien.Pose(pose), full, mask,
                                                  eps=tol, max_iterations=2000, dt=0.1, damp=1e-6)
    arm = robot.ours(q)[:6]
    if not ok or np.any(arm < robot.lower[:6] - 1e-6) or np.any(arm > robot.upper[:6] + 1e-6):
        raise IKError(f"{frame}: no arm posture reaches position {pose[:3, 3].round(3)} (error {np.linalg.norm(err):.2g})")
    return arm
