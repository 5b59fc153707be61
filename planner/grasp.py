"""Grip geometry: which hand orientations realise PG and FG, and where the object sits in the hand.

Frames: F is the flange frame (x_F tool axis, z_F palm normal n, y_F palm width; planner/robot.py).
- PG (top grasp, precision grip): palm down (n = -z world) above the object, the fingers horizontal
  at a yaw within +-PG_YAW of the radial direction (fingers pointing away from the robot, as a reach
  over the table does); the fingertips pinch the object's top: its top face lies PG_PINCH_GAP below the
  palm face, centred PG_PINCH_X along the tool axis (where the curled fingers close).
- FG (side grasp, full grip): palm vertical (n horizontal), on the robot's side of the object, facing
  the transport direction: n lies within +-FG_YAW of the radial direction from the robot base. Why the
  range: the palm must face the way the object is carried (cos 60 deg = 0.5 of the palm's push is along
  the transport), and the yaw is what lets the wrist stay in front of the bridge while the hand reaches
  under the deck (the fingers then point forward-sideways). y_F is vertical (up or down); the palm's
  lower edge sits FG_FLOOR_GAP above the object's bottom so the hand clears the supporting surface.
An object stands upright with its own yaw; once grasped it is rigid in F (`Hold`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.errors import PlannerInputError
from planner.robot import PALM_HALF_THICKNESS, PALM_HALF_WIDTH

GRIPS = ("PG", "FG")
DEG = math.pi / 180.0
PG_YAW = 75 * DEG
PG_YAW_SAMPLES = 7
PG_PINCH_GAP = 0.040  # palm face to the object's top (m): the curled fingers' depth
PG_PINCH_X = 0.110  # along the tool axis, between the palm's end and the curled fingertips (m)
FG_YAW = 60 * DEG
FG_YAW_SAMPLES = 9
FG_CONTACT_GAP = 0.003  # palm face to the object's face (m)
FG_FLOOR_GAP = 0.0085  # palm's lower edge above the object's bottom (m)
FG_PALM_X = 0.070  # the object's centre along the tool axis (m): mid-palm, where the fingers wrap
APPROACH = 0.06  # pre-grasp / retreat distance along the approach direction (m)
LIFT = 0.03  # lift off the support before the transport, and the pre-place height (m)


@dataclass(frozen=True)
class Hold:
    """How the object sits in the flange frame: centre (3,), rotation (3, 3) and half sizes (3,)."""

    grip: str
    center: np.ndarray
    rot: np.ndarray
    half: np.ndarray


def check_grip(grip: str) -> str:
    if grip not in GRIPS:
        raise PlannerInputError(f"grip: expected one of {', '.join(GRIPS)}, got {grip!r}")
    return grip


def _yaws(limit: float, samples: int) -> np.ndarray:
    return np.linspace(-limit, limit, samples)


def flange_rotations(grip: str, position: np.ndarray) -> list[tuple[np.ndarray, int]]:
    """The sampled orientation set R_F (3, 3) of the flange for `grip` at an object `position`, with the
    vertical sign s of y_F (+1 up, -1 down; always +1 for PG)."""
    check_grip(grip)
    radial = math.atan2(position[1], position[0])
    up = np.array([0.0, 0.0, 1.0])
    out = []
    if grip == "PG":
        for yaw in _yaws(PG_YAW, PG_YAW_SAMPLES):
            a = radial + yaw
            x = np.array([math.cos(a), math.sin(a), 0.0])
            z = -up
            out.append((np.column_stack([x, np.cross(z, x), z]), 1))
    else:
        for yaw in _yaws(FG_YAW, FG_YAW_SAMPLES):
            a = radial + yaw
            z = np.array([math.cos(a), math.sin(a), 0.0])
            for s in (1, -1):
                y = s * up
                out.append((np.column_stack([np.cross(y, z), y, z]), s))
    return out


def object_rotation(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def hold(grip: str, size: np.ndarray, rot_f: np.ndarray, sign: int, object_yaw: float = 0.0) -> Hold:
    """The object (extents `size` (3,) m, upright at `object_yaw`) held in a hand whose flange has world
    rotation rot_f: its pose in F."""
    check_grip(grip)
    size = np.asarray(size, float)
    rot_o = object_rotation(object_yaw)
    rot_in_f = rot_f.T @ rot_o
    h = size[2]
    if grip == "PG":
        center = np.array([PG_PINCH_X, 0.0, PALM_HALF_THICKNESS + PG_PINCH_GAP + h / 2])
    else:
        n = rot_f[:, 2]
        support = 0.5 * (size[0] * abs(n @ rot_o[:, 0]) + size[1] * abs(n @ rot_o[:, 1]))
        lift = h / 2 - (PALM_HALF_WIDTH + FG_FLOOR_GAP)  # object centre along y_F (up when s = +1)
        center = np.array([FG_PALM_X, sign * lift, PALM_HALF_THICKNESS + FG_CONTACT_GAP + support])
    return Hold(grip, center, rot_in_f, size / 2)


def flange_target(center_world: np.ndarray, rot_f: np.ndarray, held: Hold) -> np.ndarray:
    """The flange pose (4, 4) that puts the held object's centre at `center_world`."""
    pose = np.eye(4)
    pose[:3, :3] = rot_f
    pose[:3, 3] = np.asarray(center_world, float) - rot_f @ held.center
    return pose


def approach_direction(grip: str, rot_f: np.ndarray) -> np.ndarray:
    """Unit vector the hand moves along onto the object (world): the palm normal for both grips."""
    check_grip(grip)
    return rot_f[:, 2].copy()
