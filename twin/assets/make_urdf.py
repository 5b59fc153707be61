"""Generate robot.urdf: the KUKA KR 6 R900 sixx with a four-fingered 16-DoF hand, from primitive shapes.

Run `python -m twin.assets.make_urdf` (or this file) to rewrite `robot.urdf` next to it. Every dimension
lives here, once: the arm kinematics are PLATFORM.md's table (ROS-Industrial description, joint frames
unrotated, at zero the arm points along +x with the flange at x = 0.980, z = 0.435); the hand uses the
Allegro v4 dimensions of PLATFORM.md as a stand-in for the DIST hand.

Hand frame (link `palm`, fixed to the flange `link_6`, axes parallel to it):
  +x  finger direction (the flange axis, out of the wrist),
  +y  across the fingers (index at +y, middle at 0, ring at -y),
  -z  the palm normal: the side the palm faces and the fingers flex towards.
So at the arm's zero posture the palm faces down with the fingers pointing forward (a PG posture);
rolling A6 by 90 deg makes the palm vertical (an FG posture). The thumb stands on the palm face near the
wrist and flexes towards the fingers (+x): the object is held between the thumb and the curled fingers.

Grasp frames (fixed links; where the object centre sits relative to the palm once the hand has closed,
for the default 0.05 x 0.05 x 0.08 m object; z of both frames is the object's up axis):
  grasp_pg  top pinch: palm down, GRASP_PG_GAP above the object's top, fingertips and thumb on its upper
            half. Frame axes = palm axes (z up when the palm faces down).
  grasp_fg  side wrap: palm against one side face, fingers wrapping the far face, spread axis vertical.
            Frame: x = palm +x (finger direction), y = palm normal (-z of the palm), z = palm +y.

Masses: about 52 kg for the arm (the datasheet's figure; the split between links is our estimate, the
base takes the most), about 1.1 kg for the hand (Allegro v4 is 1.08 kg). Inertias are those of the
uniform solid primitives with those masses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

DEG = math.pi / 180.0

# ------------------------------------------------------------------ arm (PLATFORM.md table)
# name, parent, child, origin xyz, axis, limits (deg), max speed (deg/s), effort (N m, our estimate)
ARM_JOINTS = (
    ("A1", "base_link", "link_1", (0.0, 0.0, 0.400), (0, 0, -1), (-170, 170), 360, 300.0),
    ("A2", "link_1", "link_2", (0.025, 0.0, 0.0), (0, 1, 0), (-190, 45), 300, 300.0),
    ("A3", "link_2", "link_3", (0.455, 0.0, 0.0), (0, 1, 0), (-120, 156), 360, 150.0),
    ("A4", "link_3", "link_4", (0.0, 0.0, 0.035), (-1, 0, 0), (-185, 185), 381, 40.0),
    ("A5", "link_4", "link_5", (0.420, 0.0, 0.0), (0, 1, 0), (-120, 120), 388, 40.0),
    ("A6", "link_5", "link_6", (0.080, 0.0, 0.0), (-1, 0, 0), (-350, 350), 615, 25.0),
)

# Link bodies: (shape, size, centre xyz, rpy, mass kg). Cylinders run along their local z
# (URDF convention); rpy turns them onto the link's x where a link extends along x.
ALONG_X = (0.0, math.pi / 2, 0.0)
ARM_LINKS = {
    "base_link": [("cylinder", (0.12, 0.20), (0.0, 0.0, 0.10), (0, 0, 0), 18.0)],
    "link_1": [
        ("cylinder", (0.10, 0.20), (0.0, 0.0, -0.10), (0, 0, 0), 8.0),
        ("box", (0.16, 0.20, 0.10), (0.02, 0.0, 0.0), (0, 0, 0), 4.0),
    ],
    "link_2": [("box", (0.53, 0.10, 0.11), (0.2275, 0.0, 0.0), (0, 0, 0), 10.0)],
    "link_3": [("box", (0.14, 0.12, 0.14), (0.0, 0.0, 0.02), (0, 0, 0), 5.5)],
    "link_4": [("cylinder", (0.045, 0.36), (0.23, 0.0, 0.0), ALONG_X, 4.0)],
    "link_5": [("box", (0.09, 0.08, 0.08), (0.03, 0.0, 0.0), (0, 0, 0), 1.5)],
    "link_6": [("cylinder", (0.032, 0.012), (-0.006, 0.0, 0.0), ALONG_X, 0.3)],
}

# ------------------------------------------------------------------ hand (Allegro v4 stand-in)
PALM_SIZE = (0.095, 0.1130, 0.0408)  # along x (finger direction), y (across), z (thickness), m
WRIST_ADAPTER = (0.035, 0.012)  # cylinder radius, length between flange and palm, m
PALM_X0 = WRIST_ADAPTER[1]  # palm box starts here along x
FINGER_BASE_X = PALM_X0 + PALM_SIZE[0]
FINGER_Y = {"index": 0.0435, "middle": 0.0, "ring": -0.0435}
LINK_LENGTHS = (0.0164, 0.054, 0.0384, 0.0267)  # knuckle, proximal, middle, distal (to the tip centre)
LINK_MASSES = (0.012, 0.065, 0.036, 0.010)
# The thumb is shorter than the fingers (as Allegro's is): a full-length thumb standing out of the palm
# face would reach below the table in a top pinch on the 0.08 m object.
THUMB_LENGTHS = (0.0177, 0.0400, 0.0320, 0.0220)
THUMB_FLEXION = (-0.6, 1.6)  # rad: it can lean back towards the wrist to clear an object
TIP_RADIUS = 0.012
TIP_MASS = 0.017
FINGER_WIDTH = 0.0196  # square cross-section of the finger links
ABDUCTION = 0.47  # rad, first joint of each finger
FLEXION = (-0.2, 1.6)  # rad, the other three
THUMB_BASE = (PALM_X0 + 0.019, 0.0, -PALM_SIZE[2] / 2)  # on the palm face, near the wrist
PALM_MASS = 0.40
FINGER_EFFORT = 0.7  # N m (Allegro's joint torque is about 0.7 N m)
FINGER_SPEED = 6.0  # rad/s

# ------------------------------------------------------------------ grasp frames (default object)
OBJECT_SIZE = (0.05, 0.05, 0.08)
# PG: the object hangs below the palm, its near face 5 mm in front of the upright thumb, so the thumb
# and the curled fingertips meet its upper part; the gap keeps the upright thumb off the table.
GRASP_PG_GAP = 0.055  # palm face to object top in the top pinch, m
GRASP_X_PG = THUMB_BASE[0] + FINGER_WIDTH / 2 + 0.005 + OBJECT_SIZE[0] / 2
GRASP_PG = (GRASP_X_PG, 0.0, -(PALM_SIZE[2] / 2 + GRASP_PG_GAP + OBJECT_SIZE[2] / 2))
# FG: the palm face against the object, its far face 15 mm short of the proximal finger links flexed at
# 90 deg: where the wrapping fingers and the thumb leave the object once closed (measured in the twin:
# within 1 mm along the fingers, 7 mm off the palm as the thumb turns it by about 9 deg).
# FG: palm face against the object; the object centre sits below the palm centre along the (vertical)
# spread axis so that the ring finger stays above the table while the object stands on it.
GRASP_FG_DROP = 0.022
GRASP_X_FG = FINGER_BASE_X + LINK_LENGTHS[0] - FINGER_WIDTH / 2 - 0.015 - OBJECT_SIZE[0] / 2
GRASP_FG = (GRASP_X_FG, -GRASP_FG_DROP, -(PALM_SIZE[2] / 2 + OBJECT_SIZE[1] / 2))


@dataclass(frozen=True)
class Inertia:
    ixx: float
    iyy: float
    izz: float


def box_inertia(m: float, sx: float, sy: float, sz: float) -> Inertia:
    return Inertia(m * (sy**2 + sz**2) / 12, m * (sx**2 + sz**2) / 12, m * (sx**2 + sy**2) / 12)


def cylinder_inertia(m: float, r: float, h: float) -> Inertia:
    side = m * (3 * r**2 + h**2) / 12
    return Inertia(side, side, m * r**2 / 2)


def sphere_inertia(m: float, r: float) -> Inertia:
    i = 2 * m * r**2 / 5
    return Inertia(i, i, i)


def _f(v: float) -> str:
    return f"{v:.9g}"


def _xyz(v) -> str:
    return " ".join(_f(x) for x in v)


def _geometry(shape: str, size) -> str:
    if shape == "box":
        return f'<box size="{_xyz(size)}"/>'
    if shape == "cylinder":
        return f'<cylinder radius="{_f(size[0])}" length="{_f(size[1])}"/>'
    if shape == "sphere":
        return f'<sphere radius="{_f(size[0])}"/>'
    raise ValueError(f"unknown shape {shape!r}")


def _shape_inertia(shape: str, size, m: float) -> Inertia:
    if shape == "box":
        return box_inertia(m, *size)
    if shape == "cylinder":
        return cylinder_inertia(m, *size)
    return sphere_inertia(m, size[0])


def _rotate_inertia(i: Inertia, rpy) -> Inertia:
    """Diagonal inertia of a shape turned by rpy (only the quarter turns used here)."""
    r, p, _ = rpy
    if abs(abs(p) - math.pi / 2) < 1e-9:  # z onto x
        return Inertia(i.izz, i.iyy, i.ixx)
    if abs(abs(r) - math.pi / 2) < 1e-9:  # z onto y
        return Inertia(i.ixx, i.izz, i.iyy)
    return i


def link_xml(name: str, shapes, material: str) -> str:
    """A link with one visual and one collision element per shape and the combined inertia."""
    total = sum(s[4] for s in shapes)
    com = [sum(s[4] * s[2][k] for s in shapes) / total for k in range(3)]
    ixx = iyy = izz = 0.0
    for shape, size, c, rpy, m in shapes:
        i = _rotate_inertia(_shape_inertia(shape, size, m), rpy)
        d = [c[k] - com[k] for k in range(3)]  # parallel axis theorem, diagonal part
        ixx += i.ixx + m * (d[1] ** 2 + d[2] ** 2)
        iyy += i.iyy + m * (d[0] ** 2 + d[2] ** 2)
        izz += i.izz + m * (d[0] ** 2 + d[1] ** 2)
    parts = [f'  <link name="{name}">',
             "    <inertial>",
             f'      <origin xyz="{_xyz(com)}" rpy="0 0 0"/>',
             f'      <mass value="{_f(total)}"/>',
             f'      <inertia ixx="{_f(ixx)}" ixy="0" ixz="0" iyy="{_f(iyy)}" iyz="0" izz="{_f(izz)}"/>',
             "    </inertial>"]
    for shape, size, c, rpy, _ in shapes:
        origin = f'<origin xyz="{_xyz(c)}" rpy="{_xyz(rpy)}"/>'
        geom = _geometry(shape, size)
        parts.append(f'    <visual>{origin}<geometry>{geom}</geometry><material name="{material}"/></visual>')
        parts.append(f"    <collision>{origin}<geometry>{geom}</geometry></collision>")
    parts.append("  </link>")
    return "\n".join(parts)


FRAME_MASS = 1e-3  # kg: PhysX needs a positive mass on every articulation link, frames included


def frame_xml(name: str) -> str:
    """A frame link (no shapes) with a negligible mass so that PhysX accepts it."""
    i = _f(sphere_inertia(FRAME_MASS, 0.005).ixx)
    return (f'  <link name="{name}"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{_f(FRAME_MASS)}"/>'
            f'<inertia ixx="{i}" ixy="0" ixz="0" iyy="{i}" iyz="0" izz="{i}"/></inertial></link>')


def joint_xml(name, kind, parent, child, xyz, axis=None, limits=None, effort=0.0, speed=0.0, rpy=(0, 0, 0)) -> str:
    parts = [f'  <joint name="{name}" type="{kind}">',
             f'    <parent link="{parent}"/>',
             f'    <child link="{child}"/>',
             f'    <origin xyz="{_xyz(xyz)}" rpy="{_xyz(rpy)}"/>']
    if axis is not None:
        parts.append(f'    <axis xyz="{_xyz(axis)}"/>')
    if limits is not None:
        parts.append(f'    <limit lower="{_f(limits[0])}" upper="{_f(limits[1])}" effort="{_f(effort)}" velocity="{_f(speed)}"/>')
    parts.append("  </joint>")
    return "\n".join(parts)


def finger_chain(finger: str, base_xyz, extend, abduct_axis, flex_axis, lengths=LINK_LENGTHS, flexion=FLEXION,
                 parent="palm") -> list[str]:
    """Four links and joints of one finger: abduction, then three flexions; links extend along `extend`."""
    out = []
    names = [f"{finger}_{k}" for k in ("knuckle", "proximal", "middle", "distal")]
    xyz = base_xyz
    for j, (link, length, mass) in enumerate(zip(names, lengths, LINK_MASSES)):
        # `flexion` bounds the first flexion joint (the thumb's folds back further), FLEXION the others
        axis, lim = (abduct_axis, (-ABDUCTION, ABDUCTION)) if j == 0 else (flex_axis, flexion if j == 1 else FLEXION)
        out.append(joint_xml(f"{finger}_j{j}", "revolute", parent, link, xyz, axis, lim, FINGER_EFFORT, FINGER_SPEED))
        centre = tuple(e * length / 2 for e in extend)
        size = tuple(length if abs(e) > 0 else FINGER_WIDTH for e in extend)
        shapes = [("box", size, centre, (0, 0, 0), mass)]
        if j == 3:
            shapes.append(("sphere", (TIP_RADIUS,), tuple(e * length for e in extend), (0, 0, 0), TIP_MASS))
        out.append(link_xml(link, shapes, "finger"))
        parent, xyz = link, tuple(e * length for e in extend)
    out.append(joint_xml(f"{finger}_tip_joint", "fixed", names[-1], f"{finger}_tip", xyz))
    out.append(frame_xml(f"{finger}_tip"))
    return out


def urdf(hand: bool = True) -> str:
    """The robot as URDF text; `hand=False` gives the bare arm (the physics benchmark's anchor)."""
    parts = ['<?xml version="1.0"?>',
             "<!-- Generated by twin/assets/make_urdf.py; edit that file, not this one. -->",
             '<robot name="kuka_kr6r900sixx_hand">',
             # Neutral greys, not KUKA orange: vision segments red/green/blue objects, a yellow marker
             # and a magenta/cyan glove by chroma (twin/scenario.py's palette), and orange lies between
             # red and yellow.
             '  <material name="kuka"><color rgba="0.72 0.72 0.74 1"/></material>',
             '  <material name="dark"><color rgba="0.15 0.15 0.15 1"/></material>',
             '  <material name="finger"><color rgba="0.25 0.25 0.28 1"/></material>']
    for link, shapes in ARM_LINKS.items():
        parts.append(link_xml(link, shapes, "dark" if link in ("base_link", "link_6") else "kuka"))
    for name, parent, child, xyz, axis, (lo, hi), speed, effort in ARM_JOINTS:
        parts.append(joint_xml(name, "revolute", parent, child, xyz, axis, (lo * DEG, hi * DEG), effort, speed * DEG))
    if not hand:
        parts.append("</robot>")
        return "\n".join(parts) + "\n"
    # hand
    sx, sy, sz = PALM_SIZE
    palm_shapes = [
        ("cylinder", WRIST_ADAPTER, (PALM_X0 / 2, 0.0, 0.0), ALONG_X, 0.08),
        ("box", PALM_SIZE, (PALM_X0 + sx / 2, 0.0, 0.0), (0, 0, 0), PALM_MASS),
    ]
    parts.append(joint_xml("flange_palm", "fixed", "link_6", "palm", (0.0, 0.0, 0.0)))
    parts.append(link_xml("palm", palm_shapes, "finger"))
    for finger, y in FINGER_Y.items():
        parts += finger_chain(finger, (FINGER_BASE_X, y, 0.0), (1, 0, 0), (0, 0, 1), (0, 1, 0))
    # thumb: out of the palm face (-z), swinging about x, flexing towards +x
    parts += finger_chain("thumb", THUMB_BASE, (0, 0, -1), (1, 0, 0), (0, -1, 0), THUMB_LENGTHS, THUMB_FLEXION)
    parts.append(joint_xml("palm_grasp_pg", "fixed", "palm", "grasp_pg", GRASP_PG))
    parts.append(frame_xml("grasp_pg"))
    parts.append(joint_xml("palm_grasp_fg", "fixed", "palm", "grasp_fg", GRASP_FG, rpy=(-math.pi / 2, 0, 0)))
    parts.append(frame_xml("grasp_fg"))
    parts.append("</robot>")
    return "\n".join(parts) + "\n"


def main() -> None:
    path = Path(__file__).with_name("robot.urdf")
    path.write_text(urdf())
    print(path)


if __name__ == "__main__":
    main()
