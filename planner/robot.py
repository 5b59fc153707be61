"""The KUKA KR 6 R900 sixx with the four-finger hand, as the planner sees it: joints, shapes, grasp frames.

One robot model with the twin: `load()` reads twin/assets/robot.urdf (xml.etree, pure) for the joint
origins, axes, limits and speeds, the palm box and the fixed grasp frames `grasp_pg` / `grasp_fg`;
`default()` is the same from PLATFORM.md's table and the URDF generator's numbers, for when the file is
missing. Frames: F is the flange (link_6) and the hand's palm frame (fixed to it, axes parallel):
x_F along the fingers (the tool axis), y_F across the fingers, -z_F the palm normal.

Collision shapes enclose the URDF's link bodies (twin/assets/make_urdf.py, ARM_LINKS):
- capsules: the base column (r 0.12 m, the base cylinder and link_1), the upper arm (r 0.075 m around
  the 0.53 x 0.10 x 0.11 m box), the forearm (r 0.045 m, the cylinder from 0.05 to 0.41 m);
- boxes fixed to a link: the elbow housing (link_3), the wrist (link_5), flange and hand adapter;
- the hand: boxes in F that enclose the URDF's fingers in each hand state: the palm (URDF box); the
  thumb standing out of the palm face near the wrist (0.112 m long); and the three fingers, straight
  when "open" (OPEN synergy, bent 0.1 rad back) or curled down in front of the object when "closed",
  their tips then back under the palm beside the object ("fingertips").
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from planner.errors import RobotModelError
from planner.hand_sweep import SWEEP

DEG = math.pi / 180.0
URDF = Path(__file__).resolve().parent.parent / "twin" / "assets" / "robot.urdf"
ARM_JOINTS = ("A1", "A2", "A3", "A4", "A5", "A6")
GRASP_JOINTS = {"PG": "palm_grasp_pg", "FG": "palm_grasp_fg"}
GRASP_OBJECT = (0.05, 0.05, 0.08)  # the object size the URDF's grasp frames were tuned for (m)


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
    """A capsule around the segment from point `pa` in frame `a` to `pb` in frame `b`; radius (m).
    Frame indices: 0 = base, i = the link after joint i (6 = the flange F)."""

    name: str
    a: int
    pa: tuple[float, float, float]
    b: int
    pb: tuple[float, float, float]
    radius: float


@dataclass(frozen=True)
class LinkBox:
    """A box fixed in link frame `frame` (6 = the flange F): centre and half sizes along its axes (m).
    `hand` marks the wrist and hand shapes (the ones BT keeps below the bar)."""

    name: str
    frame: int
    center: tuple[float, float, float]
    half_size: tuple[float, float, float]
    hand: bool = True


def box(name: str, lo: tuple[float, float, float], hi: tuple[float, float, float],
        frame: int = 6, hand: bool = True) -> LinkBox:
    return LinkBox(name, frame, tuple((a + b) / 2 for a, b in zip(lo, hi)),
                   tuple((b - a) / 2 for a, b in zip(lo, hi)), hand)


PALM_X = (0.012, 0.107)  # the 0.012 m wrist adapter, then the 0.095 m palm (URDF)
PALM_HALF = (0.0565, 0.0204)  # half width (y) and half thickness (z) of the palm (URDF)

KUKA_JOINTS = (
    Joint("A1", (0.0, 0.0, 0.400), (0.0, 0.0, -1.0), -170 * DEG, 170 * DEG, 360 * DEG),
    Joint("A2", (0.025, 0.0, 0.0), (0.0, 1.0, 0.0), -190 * DEG, 45 * DEG, 300 * DEG),
    Joint("A3", (0.455, 0.0, 0.0), (0.0, 1.0, 0.0), -120 * DEG, 156 * DEG, 360 * DEG),
    Joint("A4", (0.0, 0.0, 0.035), (-1.0, 0.0, 0.0), -185 * DEG, 185 * DEG, 381 * DEG),
    Joint("A5", (0.420, 0.0, 0.0), (0.0, 1.0, 0.0), -120 * DEG, 120 * DEG, 388 * DEG),
    Joint("A6", (0.080, 0.0, 0.0), (-1.0, 0.0, 0.0), -350 * DEG, 350 * DEG, 615 * DEG),
)

ARM_CAPSULES = (
    Capsule("base", 0, (0.0, 0.0, 0.13), 1, (0.0, 0.0, 0.0), 0.12),  # starts above the table it stands on
    Capsule("upper_arm", 2, (0.0, 0.0, 0.0), 2, (0.455, 0.0, 0.0), 0.075),
    Capsule("forearm", 4, (0.095, 0.0, 0.0), 4, (0.365, 0.0, 0.0), 0.045),
)
ARM_BOXES = (
    box("elbow", (-0.07, -0.06, -0.05), (0.07, 0.06, 0.09), frame=3, hand=False),
    box("wrist", (-0.015, -0.04, -0.04), (0.075, 0.04, 0.04), frame=5),
    box("flange", (-0.012, -0.035, -0.035), (0.012, 0.035, 0.035), frame=6),
)

_PY, _PZ = PALM_HALF
PALM = box("palm", (PALM_X[0], -_PY, -_PZ), (PALM_X[1], _PY, _PZ))
HAND_SHAPES = {
    "open": (
        PALM,
        # down to the distal phalanx's fingertip sphere (twin/assets: r 13.7 mm, lowest at z -0.1447 in F
        # at the OPEN synergy): a box ending at -0.135 let a reach the planner judged 5 mm clear sweep
        # the tip through the object's top edge (campaign seed 1 world 19: PG knocked over before the
        # grasp); tests/planner/test_physical.py checks that every open-hand shape of the twin is inside
        box("thumb", (0.003, -0.0125, -0.145), (0.041, 0.0125, -_PZ)),
        box("fingers", (PALM_X[1], -_PY, -0.012), (PALM_X[1] + 0.148, _PY, 0.030)),
    ),
    "closed": (
        PALM,
        box("thumb", (0.020, -0.012, -0.130), (0.100, 0.012, -_PZ)),
        box("fingers", (PALM_X[1], -_PY, -0.110), (PALM_X[1] + 0.038, _PY, _PZ)),
        # the distal phalanges curl back under the palm, beside the held object (measured in the twin:
        # PG tips at x 0.069-0.106, z -0.108 to -0.084; FG tips at x 0.052-0.107, z -0.100 to -0.041);
        # without this box a PG placed behind the deck touched the bar's back edge with a fingertip
        box("fingertips", (0.050, -_PY, -0.112), (PALM_X[1], _PY, -0.040)),
    ),
}
# The hand while it opens at the place (twin.hand.opening from the grip's closed posture to OPEN): the
# phalanges sweep through postures neither the closed nor the open boxes hold (a FG beside a pillar
# touched it with three fingertips 0.37 s into the release: campaign seed 1 worlds 27, 31, 44). Boxes
# measured in the twin over spans of the opening (planner/hand_sweep.py, tests/planner/hand_sweep.py).
HAND_SHAPES.update({f"opening-{grip}": (PALM, *(box(f"opening_{name}", lo, hi) for name, lo, hi in rows))
                    for grip, rows in SWEEP.items()})
HAND_STATES = tuple(HAND_SHAPES)


def _pose(xyz, rpy) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()  # URDF rpy: fixed axes x, then y, then z
    t[:3, 3] = xyz
    return t


# The generator's numbers (twin/assets/make_urdf.py), used when the URDF is missing.
DEFAULT_GRASP = {
    "PG": _pose((0.0708, 0.0, -0.1154), (0.0, 0.0, 0.0)),
    "FG": _pose((0.0856, -0.022, -0.0454), (-math.pi / 2, 0.0, 0.0)),
}


@dataclass(frozen=True)
class RobotModel:
    joints: tuple[Joint, ...] = KUKA_JOINTS
    capsules: tuple[Capsule, ...] = ARM_CAPSULES
    boxes: tuple[LinkBox, ...] = ARM_BOXES
    hand: dict[str, tuple[LinkBox, ...]] = field(default_factory=lambda: dict(HAND_SHAPES))
    grasp: dict[str, np.ndarray] = field(default_factory=lambda: dict(DEFAULT_GRASP))  # T_F<-G (4, 4)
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

    def hand_boxes(self, state: str) -> tuple[LinkBox, ...]:
        if state not in self.hand:
            raise ValueError(f"hand state: expected one of {tuple(self.hand)}, got {state!r}")
        return self.hand[state]

    def key(self) -> str:
        """A stable text naming kinematics and shapes (part of the network cache key)."""
        grasp = {k: np.round(v, 6).tolist() for k, v in sorted(self.grasp.items())}
        return repr((self.joints, self.capsules, self.boxes, sorted(self.hand.items()), grasp))


def default() -> RobotModel:
    return RobotModel()


def _floats(text: str | None, n: int, where: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in (text or "").split())
    except ValueError as exc:
        raise RobotModelError(f"{where}: not numbers: {text!r}") from exc
    if len(values) != n:
        raise RobotModelError(f"{where}: expected {n} numbers, got {text!r}")
    return values


def load(path: str | Path = URDF) -> RobotModel:
    """The robot model from the twin's URDF: arm joints, grasp frames; collision shapes as above."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise RobotModelError(f"cannot read the robot description {path}: {exc}") from exc
    joints = {j.get("name"): j for j in root.iter("joint")}

    def origin(j: ET.Element, name: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
        o = j.find("origin")
        xyz = _floats(o.get("xyz", "0 0 0") if o is not None else "0 0 0", 3, f"joint {name} origin xyz")
        rpy = _floats(o.get("rpy", "0 0 0") if o is not None else "0 0 0", 3, f"joint {name} origin rpy")
        return xyz, rpy

    arm = []
    for name in ARM_JOINTS:
        j = joints.get(name)
        if j is None:
            raise RobotModelError(f"{path}: no joint {name}")
        xyz, rpy = origin(j, name)
        if any(abs(v) > 1e-9 for v in rpy):
            raise RobotModelError(f"joint {name}: rotated joint frames are not supported (rpy {rpy})")
        axis = _floats(j.find("axis").get("xyz") if j.find("axis") is not None else None, 3, f"joint {name} axis")
        lim = j.find("limit")
        if lim is None:
            raise RobotModelError(f"joint {name}: no limit")
        arm.append(Joint(name, xyz, axis, float(lim.get("lower")), float(lim.get("upper")), float(lim.get("velocity"))))
    mount = joints.get("flange_palm")
    t_mount = _pose(*origin(mount, "flange_palm")) if mount is not None else np.eye(4)
    grasp = {}
    for grip, name in GRASP_JOINTS.items():
        j = joints.get(name)
        if j is None:
            raise RobotModelError(f"{path}: no grasp frame joint {name}")
        grasp[grip] = t_mount @ _pose(*origin(j, name))
    return RobotModel(joints=tuple(arm), grasp=grasp, source=str(path))


def load_or_default(path: str | Path = URDF) -> RobotModel:
    """The URDF's model when the file exists, else PLATFORM.md's (the same numbers)."""
    return load(path) if Path(path).exists() else default()


HOME = np.array([0.0, -90.0, 90.0, 0.0, 0.0, 0.0]) * DEG  # PLATFORM.md's upright home (rad)
