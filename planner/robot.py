"""The KUKA KR 6 R900 sixx with the four-finger hand, as the planner sees it: joints and collision shapes.

Joint table from PLATFORM.md (origins in the parent frame, unrotated joint frames, axes, limits, speeds).
Collision shapes (why these numbers):
- arm links are capsules around the segments between joint origins; radii from the KR 6 R900 outline
  (base column 0.12 m, upper arm 0.07 m, forearm 0.06 m, wrist 0.045 m around the 63 mm flange);
- the hand is boxes in the flange frame F (x_F = tool axis out of the flange, z_F = palm normal n,
  y_F = palm width): the Allegro palm 0.095 x 0.113 x 0.0408 m on a 0.01 m adapter, and a finger
  envelope that depends on the hand state: "open" (fingers straight along x_F, 0.135 m) or "closed"
  (fingers curled towards the palm side, 0.04 m along x_F and 0.095 m along n).
The grasp geometry (where the object sits in F for PG and FG) lives in planner/grasp.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

DEG = math.pi / 180.0


@dataclass(frozen=True)
class Joint:
    name: str
    origin: tuple[float, float, float]  # in the parent frame (m)
    axis: tuple[float, float, float]  # unit vector in the joint frame
    lower: float  # rad
    upper: float  # rad
    max_speed: float  # rad/s


@dataclass(frozen=True)
class Capsule:
    """A capsule around the segment from joint frame `a` (point `pa`) to frame `b` (point `pb`), radius m."""

    name: str
    a: int  # frame index: 0 = base, i = after joint i (6 = flange)
    pa: tuple[float, float, float]
    b: int
    pb: tuple[float, float, float]
    radius: float


@dataclass(frozen=True)
class HandBox:
    """An oriented box fixed in the flange frame F: its centre and half sizes along x_F, y_F, z_F (m)."""

    name: str
    center: tuple[float, float, float]
    half_size: tuple[float, float, float]


def _box(name: str, lo: tuple[float, float, float], hi: tuple[float, float, float]) -> HandBox:
    c = tuple((a + b) / 2 for a, b in zip(lo, hi))
    h = tuple((b - a) / 2 for a, b in zip(lo, hi))
    return HandBox(name, c, h)


PALM_HALF_THICKNESS = 0.0204  # Allegro palm 0.0408 m along the palm normal
PALM_HALF_WIDTH = 0.0565  # 0.113 m across the finger bases
PALM_X = (0.010, 0.105)  # adapter 0.01 m, then the 0.095 m palm along the tool axis

KUKA_JOINTS = (
    Joint("A1", (0.0, 0.0, 0.400), (0.0, 0.0, -1.0), -170 * DEG, 170 * DEG, 360 * DEG),
    Joint("A2", (0.025, 0.0, 0.0), (0.0, 1.0, 0.0), -190 * DEG, 45 * DEG, 300 * DEG),
    Joint("A3", (0.455, 0.0, 0.0), (0.0, 1.0, 0.0), -120 * DEG, 156 * DEG, 360 * DEG),
    Joint("A4", (0.0, 0.0, 0.035), (-1.0, 0.0, 0.0), -185 * DEG, 185 * DEG, 381 * DEG),
    Joint("A5", (0.420, 0.0, 0.0), (0.0, 1.0, 0.0), -120 * DEG, 120 * DEG, 388 * DEG),
    Joint("A6", (0.080, 0.0, 0.0), (-1.0, 0.0, 0.0), -350 * DEG, 350 * DEG, 615 * DEG),
)

ARM_CAPSULES = (
    # the base column stands on the table: start it above the table top so it never "collides" with it
    Capsule("base", 0, (0.0, 0.0, 0.13), 1, (0.0, 0.0, 0.0), 0.12),
    Capsule("upper_arm", 2, (0.0, 0.0, 0.0), 3, (0.0, 0.0, 0.0), 0.07),
    Capsule("forearm", 3, (0.0, 0.0, 0.035), 5, (0.0, 0.0, 0.0), 0.06),
    Capsule("wrist", 5, (0.0, 0.0, 0.0), 6, (0.0, 0.0, 0.0), 0.045),
)

HAND_PALM = _box("palm", (PALM_X[0], -PALM_HALF_WIDTH, -PALM_HALF_THICKNESS),
                 (PALM_X[1], PALM_HALF_WIDTH, PALM_HALF_THICKNESS))
FINGERS_OPEN = _box("fingers", (PALM_X[1], -PALM_HALF_WIDTH, -PALM_HALF_THICKNESS),
                    (PALM_X[1] + 0.135, PALM_HALF_WIDTH, 0.030))
FINGERS_CLOSED = _box("fingers", (PALM_X[1], -PALM_HALF_WIDTH, -PALM_HALF_THICKNESS),
                      (PALM_X[1] + 0.040, PALM_HALF_WIDTH, 0.095))
HAND_STATES = ("open", "closed")


@dataclass(frozen=True)
class RobotModel:
    joints: tuple[Joint, ...] = KUKA_JOINTS
    capsules: tuple[Capsule, ...] = ARM_CAPSULES
    palm: HandBox = HAND_PALM
    fingers_open: HandBox = FINGERS_OPEN
    fingers_closed: HandBox = FINGERS_CLOSED
    source: str = "PLATFORM.md"

    @property
    def dof(self) -> int:
        return len(self.joints)

    @property
    def lower(self) -> np.ndarray:
        return np.array([j.lower for j in self.joints])

    @property
    def upper(self) -> np.ndarray:
        return np.array([j.upper for j in self.joints])

    @property
    def max_speed(self) -> np.ndarray:
        return np.array([j.max_speed for j in self.joints])

    def hand_boxes(self, state: str) -> tuple[HandBox, ...]:
        if state not in HAND_STATES:
            raise ValueError(f"hand state: expected one of {HAND_STATES}, got {state!r}")
        return (self.palm, self.fingers_open if state == "open" else self.fingers_closed)

    def key(self) -> str:
        """A stable text naming the kinematics and shapes (part of the network cache key)."""
        return repr((self.joints, self.capsules, self.palm, self.fingers_open, self.fingers_closed))


def default() -> RobotModel:
    return RobotModel()


HOME = np.array([0.0, -90.0, 90.0, 0.0, 0.0, 0.0]) * DEG  # PLATFORM.md's upright home (rad)
