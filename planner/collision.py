"""The collision model: arm capsules, hand boxes and a held object against the scene's boxes (P_O).

The scene comes from the planner's Workspace (planner/workspace.py: perceived furniture grown by the
perception margin, the cell's table, the object). Tests run on
forward-kinematic frames (M, 7, 4, 4), vectorised over postures. Margins (why): the robot's shapes get
ROBOT_MARGIN = 5 mm of clearance (tracking error of the twin's PD drives); a held object is tested
with OBJECT_MARGIN = -2 mm against its supports (SUPPORTS: table, targets), so resting on them at the
grasp and the place is contact, not collision; against the bridge it keeps CARRIED_MARGIN = 10 mm: a
PG-held object swings in the pinch during a transport (measured in the twin: tilted 6.5 deg, its lower
corner 9 mm off the rigid hold), and with -2 mm a PG + AT planned on the perceived default scene clipped
the back edge of a pillar's top with the object's swinging corner.

Self-collision (issue 11): the hand and the carried object against the arm's own links. The joint
limits keep the arm from folding into itself, but not a carried object or the hand from swinging into
the base column or the upper arm: a transport that passed the object by the robot's base knocked it
out of the hand (the shifted-scene FG + BT failure). SELF_PAIRS are tested (capsule against oriented
box, exact) with ROBOT_MARGIN; the forearm only against the carried object (the hand is fixed to it).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from planner.geometry import capsules_hit_boxes, capsules_hit_obbs, obbs_hit_boxes
from planner.grasp import Hold
from planner.robot import RobotModel
from planner.workspace import TABLE_EXTENT, Box, Workspace

ROBOT_MARGIN = 0.005
OBJECT_MARGIN = -0.002
SUPPORTS = ("table", "target")  # what a carried object may rest on (OBJECT_MARGIN)
CARRIED_MARGIN = 0.010  # m a carried object keeps to everything else: it swings in the hand (see above)
SELF_PAIRS = (  # (robot box, arm capsule) pairs that may meet; the others are joined or cannot reach
    *(("object", c) for c in ("base", "upper_arm", "forearm")),
    *((h, c) for h in ("palm", "thumb", "fingers") for c in ("base", "upper_arm")),
)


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


def scene_from(ws: Workspace, bar: bool | None = None, object_at: str | None = "start") -> Scene:
    """The planner's scene for a workspace: its obstacles (bar as `bar` says, else as perceived), plus
    the object standing at its start (object_at="start"), on a target (its name) or not at all (None)."""
    ws = ws.with_bar(bar)
    boxes = list(ws.obstacles())
    if object_at is not None:
        # the hand closes on the object: clearance to it is zero rather than ROBOT_MARGIN
        o = ws.object_box(None if object_at == "start" else object_at)
        c, half = np.add(o.lower, o.upper) / 2, np.subtract(o.upper, o.lower) / 2
        half = np.maximum(half - ROBOT_MARGIN, 1e-4)
        boxes.append(Box(o.name, o.kind, tuple(c - half), tuple(c + half)))
    b, m = ws.bridge, ws.margins
    (ty0, ty1) = TABLE_EXTENT[1]  # the primitives judge the whole crossing plane, pillars or not
    return Scene(
        names=tuple(x.name for x in boxes), kinds=tuple(x.kind for x in boxes),
        lo=np.array([x.lower for x in boxes], float), hi=np.array([x.upper for x in boxes], float),
        bar=b.bar, bar_height=b.bar_height - m.bar_z, bar_top=b.bar_top + m.bar_z,
        footprint=(b.deck[0] - m.deck_x, b.deck[1] + m.deck_x, ty0, ty1),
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


class _Shapes(NamedTuple):
    """A model's shapes in one hand state as index tables for `bodies`: every shape point's frame and
    local coordinates (the capsules' first ends, their second ends, then the boxes' centres)."""

    frame: np.ndarray  # (K,) link frame of each point
    local: np.ndarray  # (K, 3) the point in that frame
    box_frame: np.ndarray  # (B,)
    cap_names: tuple[str, ...]
    cap_r: np.ndarray
    box_names: tuple[str, ...]
    box_half: np.ndarray
    box_hand: np.ndarray


BATCHED_BODIES = 320  # postures up to which `bodies` gathers all shape points into one product (CPU time, both bit for bit)
_SHAPES: dict[tuple[int, str], tuple[RobotModel, _Shapes]] = {}


def _shapes(model: RobotModel, hand: str) -> _Shapes:
    """The shape tables of `model` with the hand `hand`, made once per model and hand state."""
    got = _SHAPES.get((id(model), hand))
    if got is not None and got[0] is model:
        return got[1]
    caps, boxes = model.capsules, (*model.boxes, *model.hand_boxes(hand))
    frame = [c.a for c in caps] + [c.b for c in caps] + [b.frame for b in boxes]
    local = [c.pa for c in caps] + [c.pb for c in caps] + [b.center for b in boxes]
    tables = _Shapes(np.array(frame, np.intp), np.array(local, float).reshape(-1, 3),
                     np.array([b.frame for b in boxes], np.intp), tuple(c.name for c in caps),
                     np.array([c.radius for c in caps]), tuple(b.name for b in boxes),
                     np.array([b.half_size for b in boxes], float), np.array([b.hand for b in boxes]))
    if len(_SHAPES) > 64:  # models made in a loop (tests): keep the cache small
        _SHAPES.clear()
    _SHAPES[(id(model), hand)] = (model, tables)
    return tables


def bodies(model: RobotModel, frames: np.ndarray, hand: str, held: Hold | None) -> Bodies:
    """Shapes of postures with link frames (M, 7, 4, 4), the hand `hand` ("open" | "closed"), holding
    `held` or nothing.

    Every shape point is R_f @ p + t_f of its link frame f; up to BATCHED_BODIES postures all of them
    in one batched product (each (3, 3) @ (3, 1) the product the per-shape `frames[:, f, :3, :3] @ p`
    makes, bit for bit: tests/planner/test_speed.py), from precomputed shape tables either way."""
    t = _shapes(model, hand)
    if len(frames) <= BATCHED_BODIES:  # one product for all points: fewer, larger array operations
        f = np.swapaxes(frames, 0, 1)[t.frame]  # (K, M, 4, 4)
        pts = (f[:, :, :3, :3] @ t.local[:, None, :, None])[..., 0] + f[:, :, :3, 3]
    else:  # many postures: the per-point products stream better than the gathered (K, M, 4, 4) copy
        pts = np.stack([frames[:, i, :3, :3] @ p + frames[:, i, :3, 3] for i, p in zip(t.frame, t.local)])
    c = len(t.cap_names)
    box_c = pts[2 * c:]
    box_rot = np.stack([frames[:, i, :3, :3] for i in t.box_frame])
    names, halves, is_hand = t.box_names, t.box_half, t.box_hand
    margins = np.full(len(names), ROBOT_MARGIN)
    if held is not None:
        flange = frames[:, -1]
        names = (*names, "object")
        box_c = np.concatenate([box_c, _object_centre(flange, held)[None]])
        box_rot = np.concatenate([box_rot, _object_rot(flange, held)[None]])
        halves = np.concatenate([halves, np.asarray(held.half, float)[None]])
        margins = np.append(margins, OBJECT_MARGIN)
        is_hand = np.append(is_hand, True)
    return Bodies(cap_names=t.cap_names, cap_p0=pts[:c], cap_p1=pts[c:2 * c], cap_r=t.cap_r,
                  box_names=names, box_c=box_c, box_rot=box_rot, box_half=halves, box_margin=margins,
                  box_hand=is_hand)


def _object_centre(flange: np.ndarray, held: Hold) -> np.ndarray:
    return flange[:, :3, :3] @ held.center + flange[:, :3, 3]


def _object_rot(flange: np.ndarray, held: Hold) -> np.ndarray:
    return flange[:, :3, :3] @ held.rot


def _bodies_shape_by_shape(model: RobotModel, frames: np.ndarray, hand: str, held: Hold | None) -> Bodies:
    """`bodies` one shape at a time (the reference of its batched product)."""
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
    support = np.isin(np.array(scene.kinds), SUPPORTS)[:, None]
    for i, name in enumerate(b.box_names):
        if b.box_margin[i] == OBJECT_MARGIN:  # the carried object: its supports by contact, the rest kept clear
            m = np.where(support, OBJECT_MARGIN, CARRIED_MARGIN)
            out[name] = obbs_hit_boxes(b.box_c[i], b.box_rot[i], b.box_half[i], scene.lo - m, scene.hi + m, 0.0)
        else:
            out[name] = obbs_hit_boxes(b.box_c[i], b.box_rot[i], b.box_half[i], scene.lo, scene.hi, b.box_margin[i])
    return out


def self_contacts(b: Bodies) -> dict[tuple[str, str], np.ndarray]:
    """(robot box, arm capsule) -> (M,) overlaps of the hand and the carried object with the arm."""
    out = {}
    for box_name, cap_name in SELF_PAIRS:
        if box_name not in b.box_names or cap_name not in b.cap_names:
            continue
        i, j = b.box_names.index(box_name), b.cap_names.index(cap_name)
        p0, p1, r = b.cap_p0[j], b.cap_p1[j], float(b.cap_r[j])
        c, half = b.box_c[i], b.box_half[i]
        # cheap exact rejection: the box's bounding sphere is farther than the radius from the segment
        d = p1 - p0
        t = np.clip(np.einsum("mi,mi->m", c - p0, d) / np.maximum(np.einsum("mi,mi->m", d, d), 1e-12), 0.0, 1.0)
        far = np.linalg.norm(c - (p0 + t[:, None] * d), axis=1) > r + np.linalg.norm(half) + ROBOT_MARGIN
        hit = np.zeros(len(c), bool)
        near = np.nonzero(~far)[0]
        if near.size:
            hit[near] = capsules_hit_obbs(p0[near], p1[near], r + ROBOT_MARGIN, c[near], b.box_rot[i][near], half)
        out[(box_name, cap_name)] = hit
    return out


@lru_cache(maxsize=64)
def _carried_margins(kinds: tuple[str, ...]) -> np.ndarray:
    """(K, 1) the carried object's margin to each scene box: OBJECT_MARGIN to its supports, else CARRIED_MARGIN."""
    out = np.where(np.isin(np.array(kinds), SUPPORTS)[:, None], OBJECT_MARGIN, CARRIED_MARGIN)
    out.flags.writeable = False
    return out


@lru_cache(maxsize=64)
def _self_pairs(box_names: tuple[str, ...], cap_names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The SELF_PAIRS present as (box index, capsule index) arrays."""
    pairs = [(box_names.index(x), cap_names.index(y)) for x, y in SELF_PAIRS if x in box_names and y in cap_names]
    i, j = np.array(pairs, np.intp).reshape(-1, 2).T
    i.flags.writeable = j.flags.writeable = False
    return i, j


def _cap_hits(b: Bodies, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(M, K): any arm capsule of posture m overlaps box k (ROBOT_MARGIN), all capsules in one call."""
    m, c = b.cap_p0.shape[1], len(b.cap_names)
    caps = capsules_hit_boxes(b.cap_p0.reshape(-1, 3), b.cap_p1.reshape(-1, 3), np.repeat(b.cap_r, m),
                              lo, hi, ROBOT_MARGIN)
    return caps.reshape(c, m, -1).any(axis=0)


def _box_hits(b: Bodies, use: np.ndarray, lo: np.ndarray, hi: np.ndarray, margin: float) -> np.ndarray:
    """(U, M, K): robot box use[u] of posture m overlaps box k, the boxes stacked into one call."""
    m = b.cap_p0.shape[1]
    half = np.repeat(b.box_half[use], m, axis=0)
    boxes = obbs_hit_boxes(b.box_c[use].reshape(-1, 3), b.box_rot[use].reshape(-1, 3, 3), half, lo, hi, margin)
    return boxes.reshape(len(use), m, -1)


def _object_hits(b: Bodies, i: int, scene: Scene) -> np.ndarray:
    """(M,): the carried object (box i) overlaps a scene box (see `contacts`)."""
    mg = _carried_margins(scene.kinds)
    return obbs_hit_boxes(b.box_c[i], b.box_rot[i], b.box_half[i], scene.lo - mg, scene.hi + mg, 0.0).any(axis=1)


def _self_hits(b: Bodies, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """(P, M): robot box i[p] meets arm capsule j[p] (ROBOT_MARGIN), exact, the pairs in one call."""
    m = b.cap_p0.shape[1]
    out = np.zeros(len(i) * m, bool)
    if len(i) == 0:
        return out.reshape(0, m)
    p0, p1 = b.cap_p0[j].reshape(-1, 3), b.cap_p1[j].reshape(-1, 3)
    r = np.repeat(b.cap_r[j], m)
    c, half = b.box_c[i].reshape(-1, 3), np.repeat(b.box_half[i], m, axis=0)
    d = p1 - p0
    t = np.clip(np.einsum("mi,mi->m", c - p0, d) / np.maximum(np.einsum("mi,mi->m", d, d), 1e-12), 0.0, 1.0)
    # cheap exact rejection: the box's bounding sphere (each box's |half| once, repeated: row for row
    # the norm of the repeated half sizes) is farther than the radius from the segment
    far = (np.linalg.norm(c - (p0 + t[:, None] * d), axis=1)
           > r + np.repeat(np.linalg.norm(b.box_half[i], axis=1), m) + ROBOT_MARGIN)
    near = np.nonzero(~far)[0]
    if near.size:
        out[near] = capsules_hit_obbs(p0[near], p1[near], r[near] + ROBOT_MARGIN, c[near],
                                      b.box_rot[i].reshape(-1, 3, 3)[near], half[near])
    return out.reshape(len(i), m)


def in_collision(scene: Scene, b: Bodies) -> np.ndarray:
    """(M,) True where any shape overlaps any scene box, or the hand or the carried object meets the
    arm: membership of P_O. The same tests as `contacts` and `self_contacts` (which name the shapes
    for reasons), with the shapes of one kind stacked into one call each: the planner's hot path."""
    m = b.cap_p0.shape[1]
    hit = np.zeros(m, bool)
    if scene.lo.shape[0]:
        hit |= _cap_hits(b, scene.lo, scene.hi).any(axis=1)
        robot = np.nonzero(b.box_margin != OBJECT_MARGIN)[0]
        for margin in sorted(set(b.box_margin[robot].tolist())):  # one call per margin (all ROBOT_MARGIN today)
            use = robot[b.box_margin[robot] == margin]
            hit |= _box_hits(b, use, scene.lo, scene.hi, float(margin)).any(axis=(0, 2))
        for i in np.nonzero(b.box_margin == OBJECT_MARGIN)[0]:  # the carried object (see `contacts`)
            hit |= _object_hits(b, int(i), scene)
    i, j = _self_pairs(b.box_names, b.cap_names)
    if len(i):
        hit |= _self_hits(b, i, j).any(axis=0)
    return hit


class NodeMasks:
    """What the network's nodes (link frames `frames` (N, 7, 4, 4)) hit, memoised per robot shape and
    scene box: the arm capsules against box k, robot box s (a LinkBox of the model) against box k, s
    against the arm's capsule c. A query's P_O over the nodes (planner/search.py) is the union of these,
    of the carried object's tests (its hold differs per query: never memoised) and of the primitive's;
    the reach and the transport of an act test the same obstacles, acts in one scene the same shapes,
    and every act the same table. Each entry is the test `in_collision` makes of those shapes, so the
    union is bit for bit its answer (tests/planner/test_speed.py). At most LIMIT entries (N bools each)
    are kept, the least recently used dropped first."""

    LIMIT = 4096  # entries of N bools: 12 MB for 3000 nodes

    def __init__(self, model: RobotModel, frames: np.ndarray):
        self.model, self.frames = model, frames
        self._memo: dict = {}
        self._bodies: dict = {}

    def _get(self, key):
        got = self._memo.pop(key, None)
        if got is not None:
            self._memo[key] = got  # most recently used last
        return got

    def _put(self, key, value: np.ndarray) -> None:
        self._memo[key] = value
        while len(self._memo) > self.LIMIT:
            self._memo.pop(next(iter(self._memo)))

    def bodies(self, hand: str, held: Hold | None) -> Bodies:
        """The nodes' shapes: the arm and hand once per hand state, the held object added per call."""
        b = self._bodies.get(hand)
        if b is None:
            b = self._bodies[hand] = bodies(self.model, self.frames, hand, None)
        if held is None:
            return b
        flange = self.frames[:, -1]
        return replace(b, box_names=(*b.box_names, "object"),
                       box_c=np.concatenate([b.box_c, _object_centre(flange, held)[None]]),
                       box_rot=np.concatenate([b.box_rot, _object_rot(flange, held)[None]]),
                       box_half=np.concatenate([b.box_half, np.asarray(held.half, float)[None]]),
                       box_margin=np.append(b.box_margin, OBJECT_MARGIN), box_hand=np.append(b.box_hand, True))

    def in_collision(self, scene: Scene, b: Bodies, hand: str) -> np.ndarray:
        """`in_collision(scene, b)` for the nodes' bodies `b` (from `bodies(hand, ...)`), from the memo."""
        m = len(self.frames)
        hit = np.zeros(m, bool)
        shapes = (*self.model.boxes, *self.model.hand_boxes(hand))
        keys = [(lo.tobytes(), hi.tobytes()) for lo, hi in zip(scene.lo, scene.hi)]
        if keys:
            hit |= self._union(("caps",), keys, lambda miss: _cap_hits(b, scene.lo[miss], scene.hi[miss]))
            for i, shape in enumerate(shapes):
                margin = float(b.box_margin[i])
                hit |= self._union(("box", shape, margin), keys,
                                   lambda miss, i=i, margin=margin: _box_hits(b, np.array([i]), scene.lo[miss],
                                                                              scene.hi[miss], margin)[0])
            for i in np.nonzero(b.box_margin == OBJECT_MARGIN)[0]:
                hit |= _object_hits(b, int(i), scene)
        si, sj = _self_pairs(b.box_names, b.cap_names)
        held_pairs = []
        for i, j in zip(si, sj):
            if i >= len(shapes):  # the carried object against the arm: its hold differs per query
                held_pairs.append((i, j))
                continue
            key = ("self", shapes[i], b.cap_names[j])
            got = self._get(key)
            if got is None:
                got = _self_hits(b, np.array([i]), np.array([j]))[0]
                self._put(key, got)
            hit |= got
        if held_pairs:
            i, j = np.array(held_pairs).T
            hit |= _self_hits(b, i, j).any(axis=0)
        return hit

    def _union(self, prefix: tuple, keys: list, compute) -> np.ndarray:
        """OR over the scene boxes `keys` of the memoised (N,) hits of one shape; the missing boxes are
        computed in one call (`compute(missing box indices)` -> (N, len(missing)))."""
        cols = [self._get((*prefix, *k)) for k in keys]
        miss = [n for n, col in enumerate(cols) if col is None]
        if miss:
            fresh = compute(np.array(miss))
            for n, col in zip(miss, fresh.T):
                col = np.ascontiguousarray(col)
                self._put((*prefix, *keys[n]), col)
                cols[n] = col
        return np.logical_or.reduce(cols)


def first_contact(scene: Scene, b: Bodies | None, index: int, hits: dict | None = None,
                  selfs: dict | None = None) -> str | None:
    """'wrist hits bar' for posture `index`, or None when it is free (for failure reasons); `hits` /
    `selfs`: `contacts` / `self_contacts` of `b` when already computed (a batch of postures)."""
    hits = contacts(scene, b) if hits is None else hits
    for name, h in hits.items():
        ks = np.nonzero(h[index])[0]
        if ks.size:
            return f"{name} hits {scene.names[ks[0]]}"
    selfs = self_contacts(b) if selfs is None else selfs
    for (box_name, cap_name), h in selfs.items():
        if h[index]:
            return f"{box_name} hits the robot's {cap_name}"
    return None
