"""Scene estimation: the Cartesian positions of bridge, object and targets from triangulated markers.

The paper's "general configuration structure": positions are measured by vision, never read from the
twin. What vision is allowed to know is the apparatus itself (`Apparatus`: where each marker sits on
the part it marks, the parts' sizes), as a robot knows the bridge it was built to work with.

Marker layout (twin.world.marker_boxes): a patch on the front (-x) face of each pillar, `below_top`
under the pillar top (= the top of the bar), and a patch on each target's top surface, `inset` in from
its front (-x) and left (+y) edges. Identification: the two markers farthest apart in y are the pillars;
of the other two the higher is the high target.

The high target's marker sits at its back-left corner instead (inset from the back edge): at the front
edge it would be 2.5 cm under the robot-side cameras' line of sight over the deck's back edge.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from services.vision.errors import NotVisible  # noqa: F401 (re-exported for callers)


TABLE_BAND = 0.03  # a target marker this close to the table top is on the low target (m)


@dataclass(frozen=True)
class Apparatus:
    """Known sizes of the parts and marker offsets on them (m)."""

    bridge_depth: float = 0.12  # extent of the bar along x
    bar_thickness: float = 0.02
    below_top: float = 0.03  # pillar marker centre under the pillar top
    pillar_width: float = 0.04
    target_size: tuple[float, float] = (0.10, 0.10)
    inset: float = 0.014  # target marker centre from the left edge and the front (low) or back (high) edge
    marker_thickness: float = 0.001
    object_size: tuple[float, float, float] = (0.05, 0.05, 0.08)

    @staticmethod
    def of(scenario) -> "Apparatus":
        """The sizes of a twin scenario's parts (sizes only: positions stay unknown to vision)."""
        b, o = scenario.bridge, scenario.object
        return Apparatus(bridge_depth=b.depth, bar_thickness=b.thickness, pillar_width=b.pillar_width,
                         target_size=tuple(scenario.targets["high"].size), object_size=tuple(o.size))


@dataclass(frozen=True)
class TargetEstimate:
    position: tuple[float, float]  # centre of the target's footprint, x, y (m)
    height: float  # its top surface above the table (m)


@dataclass(frozen=True)
class SceneEstimate:
    """bridge: centre of the bar (x, y), bar underside and top heights, the deck along x, the pillars'
    footprints (x0, y0, x1, y1); object centre and size; targets (footprint centre, size, surface)."""

    bridge_position: tuple[float, float]
    bar_top: float
    bar_height: float
    bridge_x: tuple[float, float]  # front and back of the deck along x
    targets: dict[str, TargetEstimate]
    object_position: tuple[float, float, float] | None
    object_color: str | None
    markers_seen: int
    object_color_confidence: float = 0.0
    pillars: dict[str, tuple[float, float, float, float]] = field(default_factory=dict)  # left | right
    target_size: tuple[float, float] = (0.10, 0.10)
    object_size: tuple[float, float, float] | None = None

    @property
    def missing(self) -> tuple[str, ...]:
        return tuple(g for g in ("high", "low") if g not in self.targets)

    def place_position(self, target: str, object_height: float) -> np.ndarray:
        """Where an object of `object_height` (m) has its centre once placed on `target`."""
        t = self.targets[target]
        return np.array([*t.position, t.height + object_height / 2])


def identify_markers(points: np.ndarray) -> dict[str, np.ndarray]:
    """Name the marker points: pillar_left (+y), pillar_right, and those of `high` and `low` seen.

    NotVisible without both pillar markers. Of the other markers the highest is the high target's and
    the lowest the low target's; a single one is the low target's when it lies within `TABLE_BAND` of
    the table (the low target is a pad on the table), else the high target's.
    """
    pts = np.asarray(points, float).reshape(-1, 3)
    if len(pts) < 2:
        raise NotVisible(f"scene needs the two pillar markers, {len(pts)} markers seen")
    # the pillar pair: the two markers farthest apart in y at the same height (both under the bar top)
    dy = np.abs(pts[:, None, 1] - pts[None, :, 1])
    dy[np.abs(pts[:, None, 2] - pts[None, :, 2]) > 0.02] = -1.0
    a, b = np.unravel_index(np.argmax(dy), dy.shape)
    if dy[a, b] <= 0:
        raise NotVisible("no pair of markers at one height: the pillar markers are not both seen")
    left, right = (pts[a], pts[b]) if pts[a, 1] > pts[b, 1] else (pts[b], pts[a])
    out = {"pillar_left": left, "pillar_right": right}
    rest = sorted((pts[k] for k in range(len(pts)) if k not in (a, b)), key=lambda p: -p[2])
    if len(rest) >= 2:
        out |= {"high": rest[0], "low": rest[-1]}
    elif len(rest) == 1:
        out["low" if rest[0][2] < TABLE_BAND else "high"] = rest[0]
    return out


def object_color(blobs: list[dict[str, list]], colors: tuple[str, ...]) -> tuple[str | None, float]:
    """The object colour whose largest blob is largest over the views, and its share of the area."""
    area = {c: sum(b[c][0].area for b in blobs if b.get(c)) for c in colors}
    total = sum(area.values())
    if total == 0:
        return None, 0.0
    best = max(area, key=area.get)
    return best, area[best] / total


HEIGHTS = np.arange(0.010, 0.300, 0.0002)  # candidate object heights (m), 0.2 mm apart


def object_height(rig, centre_xy, footprint, left_top_row: int, right_top_row: int) -> float:
    """The object's height above the table (m): the height whose top face, projected into each view,
    reaches up to the row where the object's silhouette begins (its blob's bounding-box top).

    Why: the rig looks down on the table from the robot's side, so the silhouette's top is the top
    face's farthest corner; with the object's centre (x, y) known to about a millimetre from the
    triangulated blob and its footprint from the apparatus, that row is a monotonic function of the
    height in each calibrated view. A pixel is the object's when its centre is inside the silhouette,
    so the continuous top lies half a pixel above the first row. Both views' answers are averaged.
    Measured over 24 perturbed worlds: services/bench/scene_error.py (object_size_z)."""
    (cx, cy), (sx, sy) = centre_xy, footprint
    corners = np.array([[cx + dx * sx / 2, cy + dy * sy / 2] for dx in (-1, 1) for dy in (-1, 1)])
    pts = np.concatenate([np.c_[corners, np.full(4, h)] for h in HEIGHTS])
    out = []
    for cam, row in ((rig.left, left_top_row), (rig.right, right_top_row)):
        top = cam.project(pts)[:, 1].reshape(len(HEIGHTS), 4).min(axis=1)  # image y falls as h grows
        out.append(float(HEIGHTS[np.argmin(np.abs(top - (row - 0.5)))]))
    return float(np.mean(out))


def estimate_scene(markers: np.ndarray, apparatus: Apparatus, object_position: np.ndarray | None = None,
                   object_color: str | None = None, color_confidence: float = 0.0,
                   object_size: tuple[float, float, float] | None = None) -> SceneEstimate:
    """A scene from the triangulated markers (m) and, if seen, the object's centre, size and colour
    (the apparatus's object size when `object_size` is not measured).

    A target whose marker was not seen is missing from `targets` (and listed in `missing`).
    """
    m = identify_markers(markers)
    ap = apparatus
    pillars = np.vstack([m["pillar_left"], m["pillar_right"]])
    front = float(pillars[:, 0].mean()) + ap.marker_thickness / 2  # the patch stands proud of the face
    top = float(pillars[:, 2].mean() + ap.below_top)
    targets = {}
    for name in ("high", "low"):
        if name not in m:
            continue  # not seen: the estimate says so by leaving it out
        p = m[name]
        dx = ap.target_size[0] / 2 - ap.inset  # marker at the front edge (low) or the back edge (high)
        targets[name] = TargetEstimate(
            (float(p[0] + (dx if name == "low" else -dx)), float(p[1] + ap.inset - ap.target_size[1] / 2)),
            float(p[2] - ap.marker_thickness / 2))
    obj = None if object_position is None else tuple(float(v) for v in object_position)
    half = ap.pillar_width / 2  # each pillar marker is centred on its pillar's front face
    feet = {side: (front, float(m[f"pillar_{side}"][1] - half), front + ap.bridge_depth, float(m[f"pillar_{side}"][1] + half))
            for side in ("left", "right")}
    return SceneEstimate(
        bridge_position=(front + ap.bridge_depth / 2, float(pillars[:, 1].mean())),
        bar_top=top, bar_height=top - ap.bar_thickness, bridge_x=(front, front + ap.bridge_depth),
        targets=targets, object_position=obj, object_color=object_color, markers_seen=len(markers),
        object_color_confidence=color_confidence, pillars=feet, target_size=tuple(ap.target_size),
        object_size=None if obj is None else tuple(object_size or ap.object_size))
