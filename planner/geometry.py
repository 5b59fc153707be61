"""Exact overlap tests of capsules and oriented boxes against axis-aligned boxes, vectorised.

The scene (planner/workspace.py) is axis-aligned boxes; the robot is capsules (arm links) and oriented boxes
(hand, carried object). Every function takes M robot shapes and K scene boxes and returns an (M, K) bool
array, True where they overlap. A `margin` (m) inflates the scene boxes (negative shrinks them, which
lets a carried object rest on its support without counting as a collision).
"""

from __future__ import annotations

import numpy as np


def point_box_distance2(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Squared distance from points p (..., 3) to boxes [lo, hi] (..., 3), broadcasting."""
    d = np.maximum(lo - p, 0.0) + np.maximum(p - hi, 0.0)
    return np.einsum("...i,...i->...", d, d)


def _overlap(first: np.ndarray, axis) -> np.ndarray:
    """(M, K) bool: the shapes' and boxes' intervals overlap on all three world axes, given the test of
    axis 0 for every pair (`first`) and `axis(i)` giving the (M, K) test of axis i. The broad phase of
    the overlap tests: one (M, K) array per axis, each op element for element the one of the (M, K, 3)
    form `np.all(..., axis=-1)` (so bit for bit its result) without the 3-wide last axis that made the
    reduction the planner's single most expensive line (most pairs are far apart: 0.6 % of a node mask's
    hand boxes are near a scene box)."""
    near = first
    for i in (1, 2):
        near &= axis(i)
    return near


def _segment_hits_box(p0: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Slab test: does the segment p0 + t d, t in [0, 1], meet the box? (broadcasting over leading axes)"""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1, t2 = (lo - p0) * inv, (hi - p0) * inv
    parallel = d == 0.0
    inside = (p0 >= lo) & (p0 <= hi)
    tmin = np.where(parallel, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
    tmax = np.where(parallel, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
    enter = np.maximum(tmin.max(axis=-1), 0.0)
    leave = np.minimum(tmax.min(axis=-1), 1.0)
    return enter <= leave


def capsules_hit_boxes(p0: np.ndarray, p1: np.ndarray, radius: np.ndarray | float,
                       lo: np.ndarray, hi: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Capsules (segments p0-p1 (M, 3), radius (M,) or scalar) against boxes [lo, hi] (K, 3): (M, K)."""
    radius = np.broadcast_to(np.asarray(radius, float), p0.shape[:1])
    lo, hi = lo - margin, hi + margin
    d = (p1 - p0)[:, None, :]
    r = radius[:, None]
    # cheap exact rejections, cheapest first: the capsule's bounding box misses the box grown by r; then
    # the rounded box lies inside the box grown by r, so no slab hit -> no overlap
    out = np.zeros((len(p0), len(lo)), dtype=bool)
    cap_lo, cap_hi = np.minimum(p0, p1) - radius[:, None], np.maximum(p0, p1) + radius[:, None]
    near = _overlap((cap_lo[:, 0, None] <= hi[None, :, 0]) & (cap_hi[:, 0, None] >= lo[None, :, 0]),
                    lambda i: (cap_lo[:, i, None] <= hi[None, :, i]) & (cap_hi[:, i, None] >= lo[None, :, i]))
    mi, ki = np.nonzero(near)
    if mi.size == 0:
        return out
    grown = _segment_hits_box(p0[mi], d[mi, 0], lo[ki] - r[mi], hi[ki] + r[mi])
    mi, ki = mi[grown], ki[grown]
    if mi.size == 0:
        return out
    out[mi, ki] = segment_box_distance2(p0[mi], p1[mi] - p0[mi], lo[ki], hi[ki]) <= radius[mi] ** 2
    return out


def segment_box_distance2(a: np.ndarray, d: np.ndarray, blo: np.ndarray, bhi: np.ndarray) -> np.ndarray:
    """Squared distance (P,) from segments a + t d, t in [0, 1] (P, 3), to boxes [blo, bhi] (P, 3), pairwise.

    Exact, in closed form: along the segment the squared distance is a convex piecewise quadratic whose
    pieces end where the segment crosses one of the box's six face planes (t = (bound - a) / d). On each
    piece the same axes lie outside the box, so its minimum is the stationary point of their sum of
    squares, clipped to the piece; the least of the seven pieces' minima is the distance. (A golden-section
    search did the same in 40 iterations of ~10 array operations each: this is ~20 operations in all.)"""
    n = len(a)
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = np.concatenate([(blo - a) / d, (bhi - a) / d], axis=1)  # (P, 6) where the planes are crossed
    cross = np.where(np.isfinite(cross), np.clip(cross, 0.0, 1.0), 0.0)  # parallel axes: no crossing
    knots = np.sort(np.concatenate([np.zeros((n, 1)), cross, np.ones((n, 1))], axis=1), axis=1)  # (P, 8)
    t0, t1 = knots[:, :-1], knots[:, 1:]  # (P, 7) pieces
    p = a[:, None, :] + ((t0 + t1) / 2)[..., None] * d[:, None, :]  # each piece's midpoint (P, 7, 3)
    below, above = p < blo[:, None, :], p > bhi[:, None, :]
    bound = np.where(below, blo[:, None, :], bhi[:, None, :])
    dd = np.where(below | above, d[:, None, :], 0.0)  # only the axes outside the box on that piece
    num = -np.einsum("pki,pki->pk", dd, a[:, None, :] - bound)
    den = np.einsum("pki,pki->pk", dd, dd)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(den > 0.0, num / den, t0)
    t = np.clip(t, t0, t1)
    f = point_box_distance2(a[:, None, :] + t[..., None] * d[:, None, :], blo[:, None, :], bhi[:, None, :])
    return f.min(axis=1)


def capsules_hit_obbs(p0: np.ndarray, p1: np.ndarray, radius: float, center: np.ndarray, rot: np.ndarray,
                      half: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Pairwise: capsule i (segment p0[i]-p1[i] (M, 3), `radius` (scalar or (M,))) against oriented box i (centre (M, 3),
    rotation (M, 3, 3) with the box axes as columns, half sizes (M, 3) or (3,)): (M,) bool. Exact: in
    the box's own frame it is an axis-aligned box, and the capsule a segment with a radius."""
    half = np.broadcast_to(np.asarray(half, float), center.shape) + margin
    inv = np.swapaxes(rot, 1, 2)
    a = (inv @ (p0 - center)[:, :, None])[..., 0]
    b = (inv @ (p1 - center)[:, :, None])[..., 0]
    return segment_box_distance2(a, b - a, -half, half) <= radius * radius


def _world_cross(v: np.ndarray) -> np.ndarray:
    """e_x, e_y, e_z crossed with each of the vectors v (P, 3, 3) (rows): (P, 9, 3)."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = np.zeros_like(x)
    ex = np.stack([o, -z, y], axis=-1)
    ey = np.stack([z, o, -x], axis=-1)
    ez = np.stack([-y, x, o], axis=-1)
    return np.concatenate([ex, ey, ez], axis=1)


def obbs_hit_boxes(center: np.ndarray, rot: np.ndarray, half: np.ndarray,
                   lo: np.ndarray, hi: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Oriented boxes (centres (M, 3), rotations (M, 3, 3) with the box axes as columns, half sizes
    (M, 3) or (3,)) against boxes [lo, hi] (K, 3): (M, K), by the separating-axis theorem (15 axes).
    The three world axes are tested first for all pairs (the oriented box's bounding box); the other
    twelve only for the pairs that survive."""
    lo, hi = lo - margin, hi + margin
    bc, be = (lo + hi) / 2, np.maximum((hi - lo) / 2, 0.0)
    m = center.shape[0]
    half = np.broadcast_to(np.asarray(half, float), (m, 3))
    ext = (np.abs(rot) @ half[:, :, None])[..., 0]  # (M, 3) half extents of the bounding box
    near = _overlap(np.abs(center[:, 0, None] - bc[None, :, 0]) <= (ext[:, 0, None] + be[None, :, 0]) + 1e-12,
                    lambda i: np.abs(center[:, i, None] - bc[None, :, i]) <= (ext[:, i, None] + be[None, :, i]) + 1e-12)
    mi, ki = np.nonzero(near)
    if mi.size == 0:
        return near
    own = np.swapaxes(rot[mi], 1, 2)  # (P, 3, 3) rows = the box's axes
    axes = np.concatenate([own, _world_cross(own)], axis=1)  # (P, 12, 3)
    offset = center[mi] - bc[ki]
    dist = np.abs((axes @ offset[:, :, None])[..., 0])
    r_scene = (np.abs(axes) @ be[ki][:, :, None])[..., 0]
    r_own = (np.abs(axes @ rot[mi]) @ half[mi][:, :, None])[..., 0]
    separated = (dist > r_scene + r_own + 1e-12).any(axis=1)
    out = np.zeros_like(near)
    out[mi[~separated], ki[~separated]] = True
    return out
