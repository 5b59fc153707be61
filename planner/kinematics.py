"""Forward kinematics and the geometric Jacobian of the arm, vectorised over many postures.

A posture is a (6,) array of joint angles in rad (A1..A6); a batch is (M, 6). Frames are 4x4 homogeneous
transforms in the world frame (robot base at the origin, table top z = 0). Frame 0 is the base, frame i
the link after joint i, frame 6 the flange F (x_F = tool axis, see planner/robot.py).
"""

from __future__ import annotations

import numpy as np

from planner.errors import PlannerInputError
from planner.robot import RobotModel


def check_postures(model: RobotModel, q: np.ndarray, name: str = "q") -> np.ndarray:
    """Validate a posture or a batch at a public entry point; returns a float (M, 6) array."""
    arr = np.asarray(q, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != model.dof:
        raise PlannerInputError(f"{name}: expected shape ({model.dof},) or (M, {model.dof}), got {np.shape(q)}")
    if not np.all(np.isfinite(arr)):
        raise PlannerInputError(f"{name}: postures must be finite")
    return arr


def _axis_rotations(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rotation matrices (M, 3, 3) about a fixed unit axis by angles (M,) (Rodrigues)."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    s, c = np.sin(angles)[:, None, None], np.cos(angles)[:, None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


_TABLES: dict[int, tuple] = {}


def _joint_tables(model: RobotModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per joint: the cross-product matrix K of its axis (J, 3, 3), K @ K, and its origin (J, 3); made
    once per model (the planner calls `fk` thousands of times per act, most with a few postures)."""
    got = _TABLES.get(id(model))
    if got is not None and got[0] is model:
        return got[1]
    k = np.array([[[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]] for x, y, z in (j.axis for j in model.joints)])
    tables = (k, k @ k, np.array([j.origin for j in model.joints], float))
    for a in tables:
        a.flags.writeable = False
    if len(_TABLES) > 64:  # models made in a loop (tests): keep the cache small
        _TABLES.clear()
    _TABLES[id(model)] = (model, tables)
    return tables


def fk(model: RobotModel, q: np.ndarray) -> np.ndarray:
    """All link frames for postures q (M, 6): returns (M, 7, 4, 4); [:, 6] is the flange F.

    Every joint's local transform is built at once (Rodrigues, R = I + sin K + (1 - cos) K^2, the same
    arithmetic as `_axis_rotations`), then chained by one batched 4 x 4 product per joint: the frames are
    bit for bit those of chaining `_axis_rotations` joint by joint (tests/planner/test_kinematics.py)."""
    q = np.asarray(q, dtype=float)
    m = q.shape[0]
    k, kk, origin = _joint_tables(model)
    qt = q.T[:, :, None, None]  # (J, M, 1, 1)
    local = np.zeros((len(k), m, 4, 4))
    local[:, :, :3, :3] = np.eye(3) + np.sin(qt) * k[:, None] + (1.0 - np.cos(qt)) * kk[:, None]
    local[:, :, :3, 3] = origin[:, None]
    local[:, :, 3, 3] = 1.0
    frames = np.empty((m, model.dof + 1, 4, 4))
    frames[:, 0] = np.eye(4)
    current = local[0]  # the identity base frame times the first local transform, exactly
    frames[:, 1] = current
    for i in range(1, len(k)):
        current = current @ local[i]
        frames[:, i + 1] = current
    return frames


def _fk_joint_by_joint(model: RobotModel, q: np.ndarray) -> np.ndarray:
    """The plain chain, one Rodrigues rotation per joint (the reference of `fk`'s test)."""
    q = np.asarray(q, dtype=float)
    m = q.shape[0]
    frames = np.empty((m, model.dof + 1, 4, 4))
    current = np.broadcast_to(np.eye(4), (m, 4, 4)).copy()
    frames[:, 0] = current
    for i, joint in enumerate(model.joints):
        local = np.broadcast_to(np.eye(4), (m, 4, 4)).copy()
        local[:, :3, :3] = _axis_rotations(np.asarray(joint.axis, float), q[:, i])
        local[:, :3, 3] = joint.origin
        current = current @ local
        frames[:, i + 1] = current
    return frames


def flange(model: RobotModel, q: np.ndarray) -> np.ndarray:
    """The flange frame F (M, 4, 4)."""
    return fk(model, q)[:, -1]


def jacobian(model: RobotModel, frames: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Geometric Jacobian (M, 6, 6) of a point (M, 3) fixed to the flange: rows vx vy vz wx wy wz."""
    m = frames.shape[0]
    jac = np.empty((m, 6, model.dof))
    for i, joint in enumerate(model.joints):
        frame = frames[:, i + 1]  # the joint rotates its own frame; its axis is fixed in it
        axis = frame[:, :3, :3] @ np.asarray(joint.axis, float)
        origin = frame[:, :3, 3]
        r = point - origin
        jac[:, 0, i] = axis[:, 1] * r[:, 2] - axis[:, 2] * r[:, 1]
        jac[:, 1, i] = axis[:, 2] * r[:, 0] - axis[:, 0] * r[:, 2]
        jac[:, 2, i] = axis[:, 0] * r[:, 1] - axis[:, 1] * r[:, 0]
        jac[:, 3:, i] = axis
    return jac
