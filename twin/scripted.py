"""Scripted pick-and-place trajectories by IK, for the twin's own tests and its physics benchmark.

Not the planner (planner/ plans with the posture network and the shared collision model): these are
straight Cartesian segments of the grasp frame, solved joint by joint with twin.ik, timed for a
moderate joint speed. They exist to check that the twin's physics holds a grasp and reports outcomes.

Errors: twin.ik.IKError when a waypoint is out of reach.
"""

from __future__ import annotations

import numpy as np

from twin import ik, layout
from twin.execution import Trajectory
from twin.robot import Robot
from twin.scenario import Scenario

FRAMES = {"PG": "grasp_pg", "FG": "grasp_fg"}
APPROACH = 0.06  # m: pre-grasp offset, straight above (PG) or back along the palm normal (FG)
STEP = 0.02  # m: Cartesian spacing of solved waypoints
SPEED = 0.6  # rad/s: the fastest joint's speed between waypoints (well below the KUKA's limits)


def rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def approach_offset(grip: str, yaw: float) -> np.ndarray:
    """Where the hand waits before closing in, relative to the object centre (m, world)."""
    if grip == "PG":
        return np.array([0.0, 0.0, APPROACH])
    return -APPROACH * rot_z(yaw)[:, 1]  # FG: grasp_fg's y axis is the palm normal


def _pose(p, yaw: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rot_z(yaw)
    T[:3, 3] = p
    return T


def cartesian(robot: Robot, grip: str, yaw: float, points, q_seed) -> list[np.ndarray]:
    """Arm postures along straight segments through `points` (object-centre positions, m)."""
    frame, out, q = FRAMES[grip], [], np.asarray(q_seed, float)
    for a, b in zip(points[:-1], points[1:]):
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / STEP)))
        for k in range(1, n + 1):
            q = ik.solve(robot, frame, _pose(a + (b - a) * k / n, yaw), q)
            out.append(q)
    return out


def timed(qs: list[np.ndarray], speed: float = SPEED, min_dt: float = 0.05) -> np.ndarray:
    """Sample times for consecutive postures so that no joint exceeds `speed` (rad/s) on average."""
    steps = [max(np.abs(b - a).max() / speed, min_dt) for a, b in zip(qs[:-1], qs[1:])]
    return np.concatenate([[0.0], np.cumsum(steps)])


def pick_and_place(robot: Robot, scenario: Scenario, grip: str, goal: str | None, yaw: float,
                   via: list | None = None, lift: float = 0.05, hold_s: float = 0.3, rise: float = 0.05) -> Trajectory:
    """Reach, grasp with `grip`, lift by `lift`, pass the `via` points, lower onto `goal`, open, back off.

    `goal` None keeps the object in the hand at the last via point (a transport without placing).
    The hand stays still while it closes and opens (`hold_s` extra for the grip to settle).
    """
    start = layout.object_start(scenario)
    off = approach_offset(grip, yaw)
    q0 = robot.arm_q
    above = start + off + [0, 0, rise]  # the hand comes down onto the pre-grasp from `rise` above it
    reach = cartesian(robot, grip, yaw, [above, start + off, start], ik.solve(robot, FRAMES[grip], _pose(above, yaw), q0))
    carry_points = [start, start + [0, 0, lift], *(np.asarray(v, float) for v in (via or []))]
    if goal is not None:
        place = layout.place_position(scenario, goal) + [0, 0, 0.003]
        carry_points += [place + [0, 0, 0.03], place]
    carry = cartesian(robot, grip, yaw, carry_points, reach[-1])
    retreat = [] if goal is None else cartesian(robot, grip, yaw, [carry_points[-1], carry_points[-1] + off], carry[-1])
    close_s, open_s = 0.8, 0.4
    qs = [q0, *reach]
    times = list(timed(qs, min_dt=0.1))
    t_close = times[-1]
    times.append(t_close + close_s + hold_s)  # hold still while closing
    qs.append(reach[-1])
    for q in carry:
        times.append(times[-1] + max(np.abs(q - qs[-1]).max() / SPEED, 0.05))
        qs.append(q)
    t_open = None
    if goal is not None:
        t_open = times[-1] + 0.1
        times.append(t_open + open_s + hold_s)
        qs.append(carry[-1])
        for q in retreat:
            times.append(times[-1] + max(np.abs(q - qs[-1]).max() / SPEED, 0.05))
            qs.append(q)
    return Trajectory(np.array(times), np.array(qs), grip, t_close, t_open, close_s, open_s)
