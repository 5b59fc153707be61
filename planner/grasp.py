"""Grip geometry: which hand orientations realise PG and FG, and where the object sits in the hand.

The grasp frames G come from the robot model (the URDF's `grasp_pg` / `grasp_fg`): G's origin is the
object's centre once the hand has closed, G's z is the object's up axis. Orientation sets (world):
- PG (top grasp): G's z up, so the palm faces down above the object; the fingers (x_G) horizontal at a
  yaw within +-PG_YAW of the radial direction from the robot base (a reach over the table points the
  fingers away from the robot; beyond 75 deg the forearm twists across the base).
- FG (side grasp): G's z up and the palm normal y_G horizontal, at a yaw FG_YAW = [0, 105] deg from
  the radial direction; the fingers (x_G) are horizontal and point away from the robot. At 0 the palm
  is on the robot's side of the object facing the transport direction (fingers to the right); at 90
  it is on the object's right side with the fingers forward, the hand flat and low, which is how it
  fits under the deck with its wrist in front of the bridge. Why the range: the fingers must point
  away from the base (x_G . radial >= 0, yaw in [0, 180]) so the arm reaches the wrist from its own
  side; past 105 deg the palm turns back towards the robot and the forearm would cross the hand.
  (The URDF puts the object low in the palm, so y_F points up and the mirrored grip does not exist.)
The approach (pre-grasp to grasp) and the retreat run along the fingers for FG (the open hand slides
in and out along the tool axis; its thumb stays behind the object's near face) and vertically for PG.
Each set is sampled at evenly spaced yaws. An object stands upright with its own yaw; once grasped it is
rigid in F (`Hold`). For another object size than the URDF's (GRASP_OBJECT) the centre moves so that the
pinched top (PG) or the bottom clearance (FG) and the contact faces stay where the URDF put them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.errors import PlannerInputError
from planner.robot import GRASP_OBJECT, RobotModel

GRIPS = ("PG", "FG")
DEG = math.pi / 180.0
PG_YAW = (-75 * DEG, 75 * DEG, 7)  # lowest, highest yaw from the radial direction (rad), samples
FG_YAW = (0.0, 105 * DEG, 8)
APPROACH = 0.06  # pre-grasp / retreat distance along the approach direction (m)
LIFT = 0.03  # lift off the support before the transport, and the pre-place height (m)
UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Hold:
    """How the object sits in the flange frame F: centre (3,), rotation (3, 3), half sizes (3,)."""

    grip: str
    center: np.ndarray
    rot: np.ndarray
    half: np.ndarray


def check_grip(grip: str) -> str:
    if grip not in GRIPS:
        raise PlannerInputError(f"grip: expected one of {', '.join(GRIPS)}, got {grip!r}")
    return grip


def rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_offsets(grip: str) -> np.ndarray:
    lo, hi, n = PG_YAW if check_grip(grip) == "PG" else FG_YAW
    return np.linspace(lo, hi, n)


def flange_rotations(model: RobotModel, grip: str, position: np.ndarray) -> np.ndarray:
    """The sampled orientation set (Y, 3, 3) of the flange F for `grip` at an object `position`."""
    radial = math.atan2(position[1], position[0])
    r_fg = model.grasp[check_grip(grip)][:3, :3]
    out = []
    for yaw in yaw_offsets(grip):
        a = radial + yaw
        h = np.array([math.cos(a), math.sin(a), 0.0])
        if grip == "PG":
            r_g = np.column_stack([h, np.cross(UP, h), UP])  # fingers along h
        else:
            r_g = np.column_stack([np.cross(h, UP), h, UP])  # palm normal along h
        out.append(r_g @ r_fg.T)
    return np.array(out)


def _support(direction: np.ndarray, size: np.ndarray, rot_o: np.ndarray) -> float:
    """Half extent of an upright box along a horizontal world direction (m)."""
    return 0.5 * (size[0] * abs(direction @ rot_o[:, 0]) + size[1] * abs(direction @ rot_o[:, 1]))


def hold(model: RobotModel, grip: str, size: np.ndarray, rot_f: np.ndarray, object_yaw: float = 0.0) -> Hold:
    """The object (extents `size` (3,) m, upright at `object_yaw` rad) grasped by a hand whose flange
    has world rotation `rot_f`: its pose in F."""
    t_fg = model.grasp[check_grip(grip)]
    size = np.asarray(size, float)
    ref = np.asarray(GRASP_OBJECT)
    rot_o = rot_z(object_yaw)
    r_fg, c = t_fg[:3, :3], t_fg[:3, 3].copy()
    axes_world = rot_f @ r_fg  # G's axes in the world
    if grip == "PG":
        c += r_fg[:, 2] * -(size[2] - ref[2]) / 2  # keep the pinched top where it was
        c += r_fg[:, 0] * (_support(axes_world[:, 0], size, rot_o) - ref[0] / 2)  # near face on the thumb
    else:
        c += r_fg[:, 2] * (size[2] - ref[2]) / 2  # keep the bottom clearance
        c += r_fg[:, 1] * (_support(axes_world[:, 1], size, rot_o) - ref[1] / 2)  # contact face on the palm
    return Hold(grip, c, rot_f.T @ rot_o, size / 2)


def flange_pose(center_world: np.ndarray, rot_f: np.ndarray, held: Hold) -> np.ndarray:
    """The flange pose (4, 4) that puts the held object's centre at `center_world` (m)."""
    pose = np.eye(4)
    pose[:3, :3] = rot_f
    pose[:3, 3] = np.asarray(center_world, float) - rot_f @ held.center
    return pose


def approach_direction(model: RobotModel, grip: str, rot_f: np.ndarray) -> np.ndarray:
    """Unit vector (world) the hand moves along onto the object: down for PG, along the fingers for FG."""
    r_g = rot_f @ model.grasp[check_grip(grip)][:3, :3]
    return -r_g[:, 2] if grip == "PG" else r_g[:, 0]
