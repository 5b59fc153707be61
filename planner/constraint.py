"""What a posture must satisfy in one phase of an act: not in P_O, and in P_F5 of the primitive.

A `Constraint` bundles the scene, the hand state, the held object and the primitive; `valid(q)` tests
postures (forward kinematics, then collision and primitive tests, vectorised), `motion_valid(a, b)`
tests the straight joint-space segment between two postures densely: samples no further apart than
DENSE_STEP of Cartesian motion anywhere on the robot (bounded by sum |dq_i| * LEVER_i, where LEVER_i is
the farthest any robot point, hand and held object included, lies from joint i's axis).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from planner.collision import Bodies, NodeMasks, Scene, bodies, contacts, first_contact, in_collision, self_contacts
from planner.grasp import Hold
from planner.kinematics import fk
from planner.primitive import check_primitive, compatible
from planner.robot import RobotModel

DENSE_STEP = 0.01  # m of Cartesian motion between two tested postures, at most
LEVER = np.array([1.20, 1.20, 0.80, 0.30, 0.40, 0.25])  # m: hand tip + held object from each joint axis


@dataclass(frozen=True)
class Constraint:
    model: RobotModel
    scene: Scene
    hand: str  # "open" | "closed"
    held: Hold | None
    primitive: str = "direct"

    def __post_init__(self) -> None:
        check_primitive(self.primitive)

    def valid_frames(self, frames: np.ndarray) -> np.ndarray:
        b = bodies(self.model, frames, self.hand, self.held)
        return ~in_collision(self.scene, b) & compatible(self.scene, b, self.primitive)

    def valid_nodes(self, masks: NodeMasks) -> np.ndarray:
        """`valid_frames(masks.frames)`, the network nodes' validity, with their memoised shape tests."""
        b = masks.bodies(self.hand, self.held)
        return ~masks.in_collision(self.scene, b, self.hand) & compatible(self.scene, b, self.primitive)

    def valid(self, q: np.ndarray, chunk: int = 4096) -> np.ndarray:
        """(M,) True for postures in P_F5 minus P_O."""
        q = np.atleast_2d(q)
        out = np.empty(len(q), dtype=bool)
        for i in range(0, len(q), chunk):
            out[i:i + chunk] = self.valid_frames(fk(self.model, q[i:i + chunk]))
        return out

    def why(self, q: np.ndarray) -> str:
        """A person's reason a posture is not valid ('wrist hits bar', 'palm over the bridge in BT')."""
        return self.whys(np.atleast_2d(q)[:1])[0]

    def whys(self, q: np.ndarray) -> list[str]:
        """`why` for each of the postures q (M, 6), in one vectorised test of them all (the same shape
        order, so the same reason, as one call per posture)."""
        q = np.atleast_2d(q)
        if len(q) == 0:
            return []
        b = bodies(self.model, fk(self.model, q), self.hand, self.held)
        hits = contacts(self.scene, b)
        selfs = self_contacts(b)
        fits = compatible(self.scene, b, self.primitive)
        out = []
        for i in range(len(q)):
            out.append(_reason(self, self.scene, hits, selfs, fits, i))
        return out


def _reason(c: Constraint, scene: Scene, hits: dict, selfs: dict, fits: np.ndarray, i: int) -> str:
    contact = first_contact(scene, None, i, hits, selfs)
    if contact:
        return contact
    if not fits[i]:
        side = "below" if c.primitive == "AT" else "above"
        return f"{c.primitive} needs the {'arm and hand above' if c.primitive == 'AT' else 'hand below'} the bar, a part is {side} it over the bridge"
    return "valid"


def _batch_key(c: Constraint) -> tuple:
    """Constraints with the same key differ at most in where the object sits in the hand: one test."""
    half = None if c.held is None else np.asarray(c.held.half, float).tobytes()
    return id(c.model), id(c.scene), c.hand, c.primitive, c.held is None, half


def _concat_bodies(parts: list[Bodies]) -> Bodies:
    """Bodies of the same shapes for several sets of postures, as one set (postures in order)."""
    if len(parts) == 1:
        return parts[0]
    first = parts[0]
    return replace(first, cap_p0=np.concatenate([b.cap_p0 for b in parts], axis=1),
                   cap_p1=np.concatenate([b.cap_p1 for b in parts], axis=1),
                   box_c=np.concatenate([b.box_c for b in parts], axis=1),
                   box_rot=np.concatenate([b.box_rot for b in parts], axis=1))


def valid_each(cs: list[Constraint], qs: list[np.ndarray], chunk: int = 4096) -> list[np.ndarray]:
    """`[c.valid(q) for c, q in zip(cs, qs)]` in as few vectorised tests as the constraints allow: the
    postures of every group of constraints that differ only in the hold (the same model, scene object,
    hand state, primitive and object size: one grasp or place set per hand orientation) are tested
    together, each posture's shapes from `bodies` with its own constraint's hold. Every test is element-
    wise per posture (forward kinematics, shapes, overlaps), so each answer is bit for bit the one call
    per constraint gives (tests/planner/test_speed.py); the planner makes ~50 such calls per act, and
    each costs ~0.3 ms of NumPy call overhead whatever its size."""
    qs = [np.atleast_2d(np.asarray(q, float)) for q in qs]
    out: list = [None] * len(cs)
    groups: dict[tuple, list[int]] = {}
    for i, c in enumerate(cs):
        groups.setdefault(_batch_key(c), []).append(i)
    for members in groups.values():
        c0 = cs[members[0]]
        sizes = [len(qs[i]) for i in members]
        total = sum(sizes)
        if total == 0:
            for i in members:
                out[i] = np.zeros(0, bool)
            continue
        q = np.concatenate([qs[i] for i in members])
        owner = np.repeat(np.arange(len(members)), sizes)
        res = np.empty(total, bool)
        for a in range(0, total, chunk):
            z = slice(a, min(a + chunk, total))
            frames = fk(c0.model, q[z])
            who = owner[z]
            cut = np.flatnonzero(np.diff(who)) + 1
            parts = [bodies(c0.model, f, c0.hand, cs[members[w[0]]].held)
                     for f, w in zip(np.split(frames, cut), np.split(who, cut))]
            b = _concat_bodies(parts)
            res[z] = ~in_collision(c0.scene, b) & compatible(c0.scene, b, c0.primitive)
        for i, r in zip(members, np.split(res, np.cumsum(sizes)[:-1])):
            out[i] = r
    return out


def owners_valid_each(cs: list[Constraint], jobs: list[tuple[np.ndarray, np.ndarray, int]],
                      stride: int = 8) -> list[np.ndarray]:
    """`[owners_valid(c, points, owner, n) for c, (points, owner, n) in zip(cs, jobs)]`, with the coarse
    and the fine pass of every job in one `valid_each` call each (each owner's answer depends on its own
    postures only: the same answers)."""
    oks = [np.ones(n, bool) for _, _, n in jobs]
    coarse_idx = []
    for points, _, _ in jobs:
        coarse = np.zeros(len(points), bool)
        coarse[::stride] = True
        coarse_idx.append((coarse, np.nonzero(coarse)[0]))
    first = valid_each(cs, [p[f] for (p, _, _), (_, f) in zip(jobs, coarse_idx)])
    rests = []
    for (points, owner, _), ok, (coarse, f), v in zip(jobs, oks, coarse_idx, first):
        if len(points):
            ok[owner[f[~v]]] = False
            rests.append(np.nonzero(~coarse & ok[owner])[0])
        else:
            rests.append(np.zeros(0, np.intp))
    second = valid_each(cs, [p[r] for (p, _, _), r in zip(jobs, rests)])
    for (_, owner, _), ok, r, v in zip(jobs, oks, rests, second):
        if len(r):
            ok[owner[r[~v]]] = False
    return oks


def paths_valid_each(cs: list[Constraint], paths: list[np.ndarray], step: float = DENSE_STEP) -> list[np.ndarray]:
    """`[paths_valid(c, p) for c, p in zip(cs, paths)]` in two vectorised tests (`owners_valid_each`)."""
    jobs = []
    for p in paths:
        p = np.asarray(p, float)
        points, owner = dense_paths(p, step)
        jobs.append((points, owner, len(p)))
    return owners_valid_each(cs, jobs)


def owners_valid(c: Constraint, points: np.ndarray, owner: np.ndarray, n: int, stride: int = 8) -> np.ndarray:
    """(n,) True where every posture of points (N, 6) that `owner` (N,) assigns to it is valid under `c`:
    exactly `np.bincount(owner[~c.valid(points)], minlength=n) == 0`, coarse to fine: every `stride`-th
    posture first, the rest only of the owners that passed (most failing edges and paths fail at a
    sample, so their other postures are never tested)."""
    ok = np.ones(n, bool)
    if len(points) == 0:
        return ok
    coarse = np.zeros(len(points), bool)
    coarse[::stride] = True
    first = np.nonzero(coarse)[0]
    ok[owner[first[~c.valid(points[first])]]] = False
    rest = np.nonzero(~coarse & ok[owner])[0]
    if len(rest):
        ok[owner[rest[~c.valid(points[rest])]]] = False
    return ok


def interpolate(a: np.ndarray, b: np.ndarray, step: float = DENSE_STEP) -> np.ndarray:
    """Postures from a to b (both included), no more than `step` m of motion apart."""
    n = max(1, int(np.ceil(np.abs(b - a) @ LEVER / step)))
    t = np.linspace(0.0, 1.0, n + 1)[:, None]
    return a + t * (b - a)


def motion_valid(c: Constraint, a: np.ndarray, b: np.ndarray, step: float = DENSE_STEP) -> bool:
    return bool(c.valid(interpolate(a, b, step)).all())


def dense_paths(paths: np.ndarray, step: float = DENSE_STEP) -> tuple[np.ndarray, np.ndarray]:
    """Every posture `motion_valid` would test along each polyline of `paths` (P, L, 6), in path order,
    all at once: (points (N, 6), owner (N,) the path each belongs to). Segment by segment the points are
    bit for bit those of `interpolate` (t = k * (1 / n), the last exactly 1, as np.linspace makes
    them), so a batched check decides exactly what the segment-by-segment one does."""
    paths = np.asarray(paths, float)
    p, length, dof = paths.shape
    if p == 0 or length == 0:
        return np.empty((0, dof)), np.empty(0, np.int64)
    if length == 1:
        return paths[:, 0].copy(), np.arange(p)
    a, b = paths[:, :-1].reshape(-1, dof), paths[:, 1:].reshape(-1, dof)
    n = np.maximum(1, np.ceil(np.abs(b - a) @ LEVER / step).astype(np.int64))  # (S,) steps per segment
    seg = np.repeat(np.arange(len(n)), n + 1)
    k = np.arange(len(seg)) - np.repeat(np.cumsum(n + 1) - (n + 1), n + 1)
    t = k * (1.0 / n[seg])
    t[k == n[seg]] = 1.0
    points = a[seg] + t[:, None] * (b[seg] - a[seg])
    return points, seg // (length - 1)


def paths_valid(c: Constraint, paths: np.ndarray, step: float = DENSE_STEP) -> np.ndarray:
    """(P,) True where every posture of path p and every straight step between them is densely valid
    (what `c.valid(path).all()` and `motion_valid` on each step say), in one vectorised test."""
    paths = np.asarray(paths, float)
    points, owner = dense_paths(paths, step)
    return owners_valid(c, points, owner, len(paths))


def first_invalid(c: Constraint, paths: np.ndarray, step: float = DENSE_STEP) -> list[str]:
    """For each path of `paths` (P, L, 6): why its first failing posture (in path order, densely) fails,
    or "valid"; one vectorised validity test for all of them."""
    points, owner = dense_paths(paths, step)
    bad = np.nonzero(~c.valid(points))[0] if len(points) else np.zeros(0, np.int64)
    first: dict[int, int] = {}
    for i in bad[::-1]:  # descending, so the earliest failure of each path is written last
        first[int(owner[i])] = int(i)
    order = sorted(first)
    reasons = dict(zip(order, c.whys(points[[first[p] for p in order]]))) if order else {}
    return [reasons.get(p, "valid") for p in range(len(paths))]
