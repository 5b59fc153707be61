"""The F5 transport primitives as posture constraints: the compatible set P_F5 (MODEL.md section 5).

"Over the bridge" is the band of the deck's depth (x0 <= x <= x1) across the whole table: a transport
crosses that plane, and the primitive says how (going round the pillars low is not AT, nor high BT).
- AT (above): while any part of the arm, hand or held object is in the band, it is above the bar's
  top. The paper: "all links of the arm in a high position".
- BT (below): while any part of the hand or held object is in the band, it is below the bar's
  underside (the hand passes under the bar and never over it).
- "direct": no constraint (every posture is compatible).
With the bar removed there is nothing to pass above or below: every posture is compatible. Shapes are probed at sample
points: 5 along each capsule (with its radius), and the 8 corners and the centre of each box (a box's
highest and lowest points are corners).
"""

from __future__ import annotations

import numpy as np

from planner.collision import ROBOT_MARGIN, Bodies, Scene
from planner.errors import PlannerInputError

PRIMITIVES = ("AT", "BT", "direct")
_T = np.linspace(0.0, 1.0, 5)


def check_primitive(primitive: str) -> str:
    if primitive not in PRIMITIVES:
        raise PlannerInputError(f"primitive: expected one of {', '.join(PRIMITIVES)}, got {primitive!r}")
    return primitive


_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)] + [[0, 0, 0]], float)


def _probe_points(b: Bodies, arm: bool) -> tuple[np.ndarray, np.ndarray]:
    """Sample points (M, P, 3) and their radii (P,): every shape for AT, the wrist and hand for BT."""
    pts, radii = [], []
    if arm:
        for i in range(len(b.cap_names)):
            seg = b.cap_p0[i][:, None, :] + _T[None, :, None] * (b.cap_p1[i] - b.cap_p0[i])[:, None, :]
            pts.append(seg)
            radii.append(np.full(_T.size, b.cap_r[i]))
    use = np.nonzero(np.ones(len(b.box_names), bool) if arm else b.box_hand)[0]
    local = _CORNERS[None] * b.box_half[use][:, None, :]  # (B, 9, 3)
    world = np.swapaxes(b.box_rot[use] @ np.swapaxes(local, 1, 2)[:, None], -1, -2) + b.box_c[use][:, :, None, :]
    pts.append(np.swapaxes(world, 0, 1).reshape(world.shape[1], -1, 3))  # (M, B * 9, 3)
    radii.append(np.zeros(len(use) * len(_CORNERS)))
    return np.concatenate(pts, axis=1), np.concatenate(radii)


def _bad_points(pts: np.ndarray, r: np.ndarray | float, scene: Scene, primitive: str) -> np.ndarray:
    """(M, P) True where probe point p (pts (M, P, 3), radius r) of posture m breaks the primitive."""
    x0, x1, y0, y1 = scene.footprint
    dx = np.maximum(np.maximum(x0 - pts[..., 0], pts[..., 0] - x1), 0.0)
    dy = np.maximum(np.maximum(y0 - pts[..., 1], pts[..., 1] - y1), 0.0)
    over = dx * dx + dy * dy < (r + ROBOT_MARGIN) ** 2  # the point's disc reaches over the footprint
    z = pts[..., 2]
    if primitive == "AT":
        return over & (z - r < scene.bar_top + ROBOT_MARGIN)
    return over & (z + r > scene.bar_height - ROBOT_MARGIN)


def _compatible_all_points(scene: Scene, b: Bodies, primitive: str) -> np.ndarray:
    """`compatible` by testing every probe point of every posture (the reference of its fast path)."""
    check_primitive(primitive)
    m = b.cap_p0.shape[1]
    if primitive == "direct" or not scene.bar:
        return np.ones(m, dtype=bool)
    pts, r = _probe_points(b, arm=primitive == "AT")
    return ~_bad_points(pts, r, scene, primitive).any(axis=1)


SLACK = 1e-9  # m: rounding allowance of the box pre-test (corners are computed to ~1e-16 m)


def compatible(scene: Scene, b: Bodies, primitive: str) -> np.ndarray:
    """(M,) True where the postures belong to P_F5 of `primitive`.

    The same probe points and tests as `_compatible_all_points` (bit for bit: each point's test is
    element-wise, so testing a subset of the (posture, box) pairs gives the same values), but a box's
    nine points are computed only where its bounding sphere (radius |half|) could put one of them over
    the footprint and on the wrong side of the bar: its centre closer than |half| + ROBOT_MARGIN to the
    footprint in x-y, and within |half| of the bar's level. Most postures' boxes are far from the deck
    (a node mask's hand boxes: most of them), and those corner points were most of the test's cost."""
    check_primitive(primitive)
    m = b.cap_p0.shape[1]
    if primitive == "direct" or not scene.bar:
        return np.ones(m, dtype=bool)
    arm = primitive == "AT"
    bad = np.zeros(m, bool)
    if arm:
        seg = b.cap_p0[:, :, None, :] + _T[None, None, :, None] * (b.cap_p1 - b.cap_p0)[:, :, None, :]  # (C, M, 5, 3)
        bad |= _bad_points(seg, b.cap_r[:, None, None], scene, primitive).any(axis=(0, 2))
    use = np.nonzero(np.ones(len(b.box_names), bool) if arm else b.box_hand)[0]
    x0, x1, y0, y1 = scene.footprint
    c = b.box_c[use]  # (B, M, 3)
    reach = (np.linalg.norm(b.box_half[use], axis=1) + SLACK)[:, None]
    dx = np.maximum(np.maximum(x0 - c[..., 0], c[..., 0] - x1), 0.0)
    dy = np.maximum(np.maximum(y0 - c[..., 1], c[..., 1] - y1), 0.0)
    near = np.hypot(dx, dy) < reach + ROBOT_MARGIN
    if arm:
        near &= c[..., 2] - reach < scene.bar_top + ROBOT_MARGIN
    else:
        near &= c[..., 2] + reach > scene.bar_height - ROBOT_MARGIN
    bi, mi = np.nonzero(near & ~bad)
    if bi.size:
        local = _CORNERS[None] * b.box_half[use][:, None, :]  # (B, 9, 3), as _probe_points makes them
        pts = np.swapaxes(b.box_rot[use][bi, mi] @ np.swapaxes(local, 1, 2)[bi], -1, -2) + c[bi, mi][:, None, :]
        bad[mi[_bad_points(pts, 0.0, scene, primitive).any(axis=1)]] = True
    return ~bad
