"""The collision model: arm capsules, hand boxes and a held object against the scene's boxes (P_O).

The scene comes from twin/layout.py (the same boxes the twin builds its bodies from). Tests run on
forward-kinematic frames (M, 7, 4, 4), vectorised over postures. Margins (why): the robot's shapes get
ROBOT_MARGIN = 5 mm of clearance (tracking error of the twin's PD drives); a held object is tested
with OBJECT_MARGIN = -2 mm, so resting on the table or a target at the grasp and the place is contact,
not collision. There is no self-collision test; the joint limits keep the arm from folding into itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.geometry import capsules_hit_boxes, obbs_hit_boxes
from planner.grasp import Hold
from planner.robot import RobotModel
from twin import layout
from twin.scenario import Scenario

ROBOT_MARGIN = 0.005
OBJECT_MARGIN = -0.002


@dataclass(frozen=True)
class Scene:
    """Obstacle boxes (K, 3) lower/upper corners with names and kinds, plus the bridge's geometry."""

    names: tuple[str, ...]
    kinds: tuple[str, ...]
    lo: np.ndarray
    hi: np.ndarray
    bar: bool
    bar_height: float  # underside of the bar (m)
    bar_top: float
    footprint: tuple[float, float, float, float]  # x0, x1 of the deck; y0, y1 of the table (m)

    def without(self, kinds: tuple[str, ...] = (), names: tuple[str, ...] = ()) -> "Scene":
        keep = [i for i, (n, k) in enumerate(zip(self.names, self.kinds)) if k not in kinds and n not in names]
        return Scene(tuple(self.names[i] for i in keep), tuple(self.kinds[i] for i in keep),
                     self.lo[keep], self.hi[keep], self.bar, self.bar_height, self.bar_top, self.footprint)

    def key(self) -> str:
        return repr((self.names, np.round(self.lo, 6).tolist(), np.round(self.hi, 6).tolist()))


def scene_from(scenario: Scenario, bar: bool | None = None, object_at: str | None = "start") -> Scene:
    """The planner's scene for a scenario: layout.obstacles, plus the object standing at its start
    (object_at="start"), on a target (its name) or not at all (None)."""
    boxes = list(layout.obstacles(scenario, bar))
    if object_at is not None:
        # the hand closes on the object: clearance to it is zero rather than ROBOT_MARGIN
        o = layout.object_box(scenario, None if object_at == "start" else object_at)
        half = tuple(max(h - ROBOT_MARGIN, 1e-4) for h in o.half_size)
        boxes.append(layout.Box(o.name, o.kind, o.center, half))
    b = scenario.bridge
    bx, by = b.position
    (ty0, ty1) = layout.TABLE_EXTENT[1]  # the primitives judge the whole crossing plane, pillars or not
    present = b.bar if bar is None else bar
    return Scene(
        names=tuple(x.name for x in boxes), kinds=tuple(x.kind for x in boxes),
        lo=np.array([x.lower for x in boxes]), hi=np.array([x.upper for x in boxes]),
        bar=present, bar_height=b.bar_height, bar_top=b.bar_height + b.thickness,
        footprint=(bx - b.depth / 2, bx + b.depth / 2, ty0, ty1),
    )


@dataclass(frozen=True)
class Bodies:
    """The robot's shapes for M postures, in the world frame."""

    cap_names: tuple[str, ...]
    cap_p0: np.ndarray  # (C, M, 3)
    cap_p1: np.ndarray
    cap_r: np.ndarray  # (C,)
    box_names: tuple[str, ...]
    box_c: np.ndarray  # (B, M, 3)
    box_rot: np.ndarray  # (B, M, 3, 3)
    box_half: np.ndarray  # (B, 3)
    box_margin: np.ndarray  # (B,)
    box_hand: np.ndarray  # (B,) bool: wrist, hand or held object


def bodies(model: RobotModel, frames: np.ndarray, hand: str, held: Hold | None) -> Bodies:
    """Shapes of postures with link frames (M, 7, 4, 4), the hand `hand` ("open" | "closed"), holding
    `held` or nothing."""
    def at(frame_index: int, point: tuple[float, float, float]) -> np.ndarray:
        f = frames[:, frame_index]
        return f[:, :3, :3] @ np.asarray(point, float) + f[:, :3, 3]

    caps = model.capsules
    names, cs, rots, halves, margins, is_hand = [], [], [], [], [], []
    for box in (*model.boxes, *model.hand_boxes(hand)):
        names.append(box.name)
        cs.append(at(box.frame, box.center))
        rots.append(frames[:, box.frame, :3, :3])
        halves.append(box.half_size)
        margins.append(ROBOT_MARGIN)
        is_hand.append(box.hand)
    if held is not None:
        flange = frames[:, -1]
        names.append("object")
        cs.append(flange[:, :3, :3] @ held.center + flange[:, :3, 3])
        rots.append(flange[:, :3, :3] @ held.rot)
        halves.append(held.half)
        margins.append(OBJECT_MARGIN)
        is_hand.append(True)
    return Bodies(
        cap_names=tuple(c.name for c in caps),
        cap_p0=np.stack([at(c.a, c.pa) for c in caps]), cap_p1=np.stack([at(c.b, c.pb) for c in caps]),
        cap_r=np.array([c.radius for c in caps]),
        box_names=tuple(names), box_c=np.stack(cs), box_rot=np.stack(rots),
        box_half=np.array(halves, float), box_margin=np.array(margins), box_hand=np.array(is_hand),
    )


def contacts(scene: Scene, b: Bodies) -> dict[str, np.ndarray]:
    """Body name -> (M, K) overlaps with the scene's boxes."""
    out = {}
    if scene.lo.shape[0] == 0:
        m = b.cap_p0.shape[1]
        return {n: np.zeros((m, 0), bool) for n in (*b.cap_names, *b.box_names)}
    for i, name in enumerate(b.cap_names):
        out[name] = capsules_hit_boxes(b.cap_p0[i], b.cap_p1[i], b.cap_r[i], scene.lo, scene.hi, ROBOT_MARGIN)
    for i, name in enumerate(b.box_names):
        out[name] = obbs_hit_boxes(b.box_c[i], b.box_rot[i], b.box_half[i], scene.lo, scene.hi, b.box_margin[i])
    return out


def in_collision(scene: Scene, b: Bodies) -> np.ndarray:
    """(M,) True where any shape overlaps any scene box: membership of P_O."""
    hits = contacts(scene, b)
    return np.any([h.any(axis=1) for h in hits.values()], axis=0)


def first_contact(scene: Scene, b: Bodies, index: int) -> str | None:
    """'wrist hits bar' for posture `index`, or None when it is free (for failure reasons)."""
    for name, h in contacts(scene, b).items():
        ks = np.nonzero(h[index])[0]
        if ks.size:
            return f"{name} hits {scene.names[ks[0]]}"
    return None
