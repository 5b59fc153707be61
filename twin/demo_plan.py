"""The demonstrator's act as pure geometry: glove boxes, grasp frames and a minimum-jerk hand path.

No SAPIEN here (twin.demonstrator puts the plan in a scene), so vision and trial code can use the plan
as ground truth. The hand frame: x points along the fingers, z is the palm normal (the magenta side),
y = z x x. The glove is magenta on the palm side and cyan on the back (twin.scenario's palette).

Grips (what vision reads from palm orientation, ARCHITECTURE.md section 5):
  PG: palm down, arched over the object (z = -z_world), fingers towards the robot (x = -x_world): the
      cameras see the cyan back on top; hand and object stacked do not fit under the bar.
  FG: palm vertical against the object's +y face, facing it (z = -y_world), fingers towards the robot,
      thumb over the top: the robot-side cameras see the magenta palm beside the object.
The hand starts and ends at a rest pose above the far (+x) end of the table, away from the robot.

Transports: AT lifts the object over the bar (5 cm clear), BT slides it 12 mm above the table under the
bar. `check_clearance` refuses what a hand cannot do (ClearanceError, a ValueError, naming the obstacle,
phase and time): with the bar present for the human only PG + AT to the high target and FG + BT to the
low one pass (the paper's two natural acts); without the bar the others pass too, except BT to the high
target, whose platform stands in the way of a low slide.
The same seed gives the same plan; the seed varies phase durations and via points a little, as a human
would (at most 10 % and 3 mm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from twin import layout
from twin.scenario import Scenario

PALM, BACK, SLEEVE = "palm", "back", "sleeve"  # glove parts by colour role


@dataclass(frozen=True)
class GloveBox:
    """One box of the glove in the hand frame: centre (m), half extents (m), rotation about y (rad)."""

    name: str
    part: str  # palm | back | sleeve
    center: tuple[float, float, float]
    half: tuple[float, float, float]
    pitch: float = 0.0  # rotation about the hand's y axis; negative bends +x towards +z (the palm side)

    def matrix(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler("y", self.pitch).as_matrix()
        T[:3, 3] = self.center
        return T


def _two_layer(name: str, x0: float, x1: float, y: float, half_y: float, z_palm: float, z_back: float,
               pitch: float = 0.0, origin=(0.0, 0.0, 0.0)) -> list[GloveBox]:
    """A segment from x0 to x1 (before pitch) with a magenta layer on +z and a cyan layer on -z."""
    R = Rotation.from_euler("y", pitch).as_matrix()
    out = []
    for part, zc, hz in ((PALM, z_palm / 2, z_palm / 2), (BACK, -z_back / 2, z_back / 2)):
        c = np.asarray(origin) + R @ [(x0 + x1) / 2, y, zc]
        out.append(GloveBox(f"{name}_{part}", part, tuple(c), ((x1 - x0) / 2, half_y, hz), pitch))
    return out


def glove() -> tuple[GloveBox, ...]:
    """An adult hand's proportions: palm 0.09 x 0.075 x 0.026 m, four fingers of two segments, a thumb."""
    boxes = _two_layer("palm", -0.045, 0.045, 0.0, 0.037, 0.012, 0.014)
    for i, y in enumerate((-0.027, -0.009, 0.009, 0.027)):
        boxes += _two_layer(f"finger{i}", 0.045, 0.085, y, 0.0075, 0.008, 0.010)
        boxes += _two_layer(f"finger{i}_tip", 0.0, 0.032, y, 0.007, 0.007, 0.009, pitch=-math.pi / 4,
                            origin=(0.085, 0.0, 0.0))
    boxes += _two_layer("thumb", -0.01, 0.035, -0.048, 0.009, 0.009, 0.009)
    cuff = math.radians(30.0)  # the wrist sleeve rises behind the back of the hand
    c = np.array([-0.045, 0.0, -0.007]) + 0.025 * np.array([-math.cos(cuff), 0.0, -math.sin(cuff)])
    boxes.append(GloveBox("sleeve", SLEEVE, tuple(c), (0.025, 0.032, 0.018), -cuff))
    return tuple(boxes)


GLOVE = glove()


def grasp_frame(scenario: Scenario, grip: str) -> np.ndarray:
    """Object-from-hand 4x4 of a grip (the hand's pose in the object's frame, object axes = world axes)."""
    sx, sy, sz = scenario.object.size
    T = np.eye(4)
    if grip == "PG":
        T[:3, :3] = np.column_stack([(-1, 0, 0), (0, 1, 0), (0, 0, -1)])
        T[:3, 3] = (0.01, 0.0, sz / 2 + 0.012 + 0.018)  # arched: fingertips on the top
    elif grip == "FG":
        T[:3, :3] = np.column_stack([(-1, 0, 0), (0, 0, -1), (0, -1, 0)])
        T[:3, 3] = (0.01, sy / 2 + 0.012 + 0.002, 0.005)
    else:
        raise ValueError(f"grip: expected PG or FG, got {grip!r}")
    return T


def min_jerk(tau) -> np.ndarray:
    """Minimum-jerk time scaling s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 on [0, 1] (Flash & Hogan 1985)."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


@dataclass(frozen=True)
class Segment:
    """A point-to-point minimum-jerk move of the hand from pose a to pose b during [t0, t1] (s)."""

    phase: str  # reach | grasp | lift | transport | place | release | withdraw
    t0: float
    t1: float
    a: np.ndarray  # world-from-hand 4x4
    b: np.ndarray
    holding: bool

    @cached_property
    def turn(self) -> Slerp | None:
        """The orientation's interpolation over the move (None: a and b are oriented alike), made once
        per segment: the demonstrator poses the hand at every physics step (50 per frame)."""
        if np.allclose(self.a[:3, :3], self.b[:3, :3]):
            return None
        return Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([self.a[:3, :3], self.b[:3, :3]])))


@dataclass(frozen=True)
class Plan:
    """The whole demonstration: segments back to back, the grasp offset, and the human's bar."""

    segments: tuple[Segment, ...]
    grasp: np.ndarray  # object-from-hand while holding
    grip: str
    transport: str
    goal: str
    bar: bool
    occlusion: str

    @property
    def duration(self) -> float:
        return self.segments[-1].t1

    @property
    def grasp_time(self) -> float:
        """When the hand has closed on the object (the occluder may come up from here)."""
        return next(s.t1 for s in self.segments if s.phase == "grasp")

    def segment_at(self, t: float) -> Segment:
        for s in self.segments:
            if t < s.t1:
                return s
        return self.segments[-1]

    def hand_pose(self, t: float) -> np.ndarray:
        """World-from-hand 4x4 at time t (s); the rest pose before 0 and after the end."""
        s = self.segment_at(t)
        u = float(min_jerk((t - s.t0) / max(s.t1 - s.t0, 1e-9)))
        T = np.eye(4)
        T[:3, 3] = (1 - u) * s.a[:3, 3] + u * s.b[:3, 3]
        T[:3, :3] = s.b[:3, :3] if s.turn is None else s.turn(u).as_matrix()
        return T

    def holding(self, t: float) -> bool:
        return 0.0 <= t < self.duration and self.segment_at(t).holding

    def object_pose(self, t: float) -> np.ndarray:
        """World-from-object while held (only meaningful when `holding(t)`)."""
        return self.hand_pose(t) @ self.hand_from_object

    @cached_property
    def hand_from_object(self) -> np.ndarray:
        return np.linalg.inv(self.grasp)


def _pose(R: np.ndarray, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def rest_pose(scenario: Scenario) -> np.ndarray:
    """Palm down above the far end of the table, beyond the targets, out of the robot's way."""
    far = max(t.position[0] + t.size[0] / 2 for t in scenario.targets.values())
    return _pose(grasp_frame(scenario, "PG")[:3, :3], (far + 0.12, 0.10, 0.34))


def object_waypoints(scenario: Scenario, transport: str, goal: str, jitter) -> list[np.ndarray]:
    """Object centre via points from lift-off to set-down (m). AT flies over the bar; BT slides under it."""
    s = scenario
    hx, _, hz = (v / 2 for v in s.object.size)
    start = layout.object_start(s)
    b = s.bridge
    bar_top = b.bar_height + b.thickness
    place = layout.place_position(s, goal) + [*jitter, 0.0]
    surface = layout.surface_height(s, goal)
    drop = 0.002  # set the object down this far above the surface; physics lets it settle
    pts = [start]
    if transport == "AT":
        fly = max(bar_top, surface) + 0.05 + hz
        pts += [start + [0, 0, fly - start[2]], np.r_[place[:2], fly]]
    else:
        slide = 0.012 + hz
        pts.append(start + [0, 0, slide - start[2]])
        if surface + drop > 0.012:
            # rise in front of the target, then step onto it
            front = s.targets[goal].position[0] - s.targets[goal].size[0] / 2
            rise = surface + 0.02 + hz
            pts += [np.r_[front - hx - 0.06, place[1], slide], np.r_[front - hx - 0.06, place[1], rise],
                    np.r_[place[:2], rise]]
        else:
            pts.append(np.r_[place[:2], slide])
    pts.append(place + [0, 0, drop])
    return pts


def plan(scenario: Scenario) -> Plan:
    """The scenario's demonstration as timed hand segments (deterministic in scenario.seed)."""
    d = scenario.demonstration
    rng = np.random.default_rng(scenario.seed)
    G = grasp_frame(scenario, d.grip)
    R = G[:3, :3]
    start = layout.object_start(scenario)
    grasp = _pose(np.eye(3), start) @ G
    grasp[:3, 3] += np.r_[rng.uniform(-0.002, 0.002, 2), 0.0]
    approach = np.array([0, 0, 0.08]) if d.grip == "PG" else np.array([0, 0.08, 0.02])
    pre = _pose(R, grasp[:3, 3] + approach)
    clear = layout.bridge(scenario, bar=True)[0].upper[2] + 0.16  # above the bridge with the hand
    high_pre = _pose(R, np.r_[pre[:3, 3][:2], max(clear, pre[2, 3])])
    rest = rest_pose(scenario)
    rest[:3, 3] += np.r_[rng.uniform(-0.01, 0.01, 2), 0.0]

    seg: list[Segment] = []

    def add(phase: str, b: np.ndarray, duration: float, holding: bool) -> None:
        a = seg[-1].b if seg else rest
        t0 = seg[-1].t1 if seg else 0.0
        seg.append(Segment(phase, t0, t0 + duration * rng.uniform(0.9, 1.1), a, b, holding))

    def travel(p: np.ndarray, q: np.ndarray) -> float:
        return max(0.35, float(np.linalg.norm(q[:3, 3] - p[:3, 3])) / 0.35)  # about 0.35 m/s peak-to-peak

    add("reach", high_pre, travel(rest, high_pre), False)
    add("reach", pre, travel(high_pre, pre), False)
    add("reach", grasp, 0.5, False)
    add("grasp", grasp, 0.3, False)  # the fingers close (the glove is rigid: a pause)
    wps = object_waypoints(scenario, d.transport, d.goal, rng.uniform(-0.003, 0.003, 2))
    for i, p in enumerate(wps[1:], start=1):
        phase = "lift" if i == 1 else ("place" if i == len(wps) - 1 else "transport")
        b = _pose(np.eye(3), p) @ G
        add(phase, b, travel(seg[-1].b, b), True)
    placed = seg[-1].b
    add("release", placed, 0.25, False)
    back = placed.copy()
    # open away from the object: PG lifts off along the back of the hand; FG slides off forwards (its
    # fingertips wrap the object's front face, its palm lies along the side)
    back[:3, 3] += (0.0, 0.0, 0.03) if d.grip == "PG" else (-0.04, 0.0, 0.0)
    add("withdraw", back, 0.35, False)
    x0, x1 = layout.bridge(scenario, bar=True)[0].lower[0], layout.bridge(scenario, bar=True)[0].upper[0]
    if d.bar and x0 <= placed[0, 3] <= x1 + 0.05 and placed[2, 3] < scenario.bridge.bar_height:
        out = back.copy()  # under the deck: leave through the front opening first
        out[0, 3] = x0 - 0.15
        add("withdraw", out, travel(back, out), False)
    up = seg[-1].b.copy()
    up[2, 3] = max(clear, up[2, 3])
    add("withdraw", up, travel(seg[-1].b, up), False)
    add("withdraw", rest, travel(up, rest), False)
    return Plan(tuple(seg), G, d.grip, d.transport, d.goal, d.bar, d.occlusion)


class ClearanceError(ValueError):
    """The demonstration would take the hand or the carried object through something solid."""


_SIGNS = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
# every glove box's 8 corners in the hand frame, homogeneous, (4, 8 * len(GLOVE))
_CORNERS = np.concatenate([box.matrix() @ np.c_[_SIGNS * box.half, np.ones(8)].T for box in GLOVE], axis=1)


def glove_aabbs(hand: np.ndarray) -> np.ndarray:
    """World-axis bounding boxes (N, 2, 3) of every glove box at world-from-hand `hand` (conservative)."""
    world = (hand @ _CORNERS)[:3].T.reshape(len(GLOVE), 8, 3)
    return np.stack([world.min(axis=1), world.max(axis=1)], axis=1)


def _first_overlap(lo: np.ndarray, hi: np.ndarray, boxes: list[layout.Box], margin: float):
    """The first obstacle any of the boxes [lo, hi] (N, 3) overlaps by more than `margin`, or None."""
    b_lo = np.array([b.lower for b in boxes]) + margin
    b_hi = np.array([b.upper for b in boxes]) - margin
    hit = np.all((lo[:, None] < b_hi[None]) & (hi[:, None] > b_lo[None]), axis=2).any(axis=0)
    return boxes[int(np.argmax(hit))] if hit.any() else None


def check_clearance(scenario: Scenario, p: Plan, step: float = 0.02, margin: float = 0.001,
                    extra: tuple[layout.Box, ...] = ()) -> None:
    """Raise ClearanceError naming the phase, time and obstacle where the hand (or the object it carries)
    would pass through the table, a pillar, the bar (when present for the human), a target or one of
    the `extra` boxes (the other objects of a sequence, twin.demo_sequence)."""
    obstacles = [*layout.obstacles(scenario, bar=p.bar), *extra]
    half = np.asarray(scenario.object.size) / 2
    bar = f"bar {'present' if p.bar else 'absent'} for the human"
    for t in np.arange(0.0, p.duration + step, step):
        boxes = glove_aabbs(p.hand_pose(t))
        box = _first_overlap(boxes[:, 0], boxes[:, 1], obstacles, margin)
        seg = p.segment_at(t)
        if box is not None:
            raise ClearanceError(f"demonstration {p.grip}+{p.transport} to {p.goal}: the hand hits {box.name} "
                                 f"during {seg.phase} at t = {t:.2f} s ({bar})")
        if p.holding(t) and seg.phase == "transport":
            c = p.object_pose(t)[:3, 3]
            box = _first_overlap((c - half)[None], (c + half)[None], obstacles, margin)
            if box is not None:
                raise ClearanceError(f"demonstration {p.grip}+{p.transport} to {p.goal}: the object hits "
                                     f"{box.name} during transport at t = {t:.2f} s ({bar})")


def playable(scenario: Scenario) -> Plan:
    """The scenario's demonstration planned and checked: the one feasibility test of a demonstration.

    The twin's demonstrator plays only what passes here, and `twin.scenario.check` (hence `mirrorfield
    scenario check` and the campaign's world draws) refuses what does not: ClearanceError naming the
    obstacle, phase and time.
    """
    p = plan(scenario)
    check_clearance(scenario, p)
    return p
