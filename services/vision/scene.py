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

Each marker's point is its patch fitted to its silhouettes in both views (`fit_marker`, started from the
triangulated blob centroids): on the campaign's worlds that halves the furniture error (p95 4.1 -> 2.2 mm,
max 6.1 -> 3.4 mm over 30 worlds of seed 1; disparity error p95 0.39 -> 0.21 px; docs/campaign/README.md).

What is measured rather than known (issue 11): the object's centre and size (`fit_box`, from its
silhouettes in both calibrated views; the apparatus's object size is only the fit's starting point) and
whether the bar lies on the pillars (`bar_present`, from the grey of its top face against the pillar
tops'). Measured error: services/bench/scene_error.py.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from services.vision.errors import NotVisible  # noqa: F401 (re-exported for callers)


TABLE_BAND = 0.03  # a target marker this close to the table top is on the low target (m)


@dataclass(frozen=True)
class Apparatus:
    """Known sizes of the parts and marker offsets on them (m).

    `object_size` is the object's nominal size: only the starting point of its measurement
    (`fit_box`), never reported as the object's size."""

    bridge_depth: float = 0.12  # extent of the bar along x
    bar_thickness: float = 0.02
    below_top: float = 0.03  # pillar marker centre under the pillar top
    pillar_width: float = 0.04
    target_size: tuple[float, float] = (0.10, 0.10)
    inset: float = 0.014  # target marker centre from the left edge and the front (low) or back (high) edge
    marker_thickness: float = 0.001
    marker_size: float = 0.02  # side of a square marker patch (twin.world.MARKER_SIZE)
    object_size: tuple[float, float, float] = (0.05, 0.05, 0.08)

    @staticmethod
    def of(scenario) -> "Apparatus":
        """The sizes of a twin scenario's furniture (sizes only: positions stay unknown to vision; the
        object's size is measured, so it keeps the nominal one)."""
        b = scenario.bridge
        return Apparatus(bridge_depth=b.depth, bar_thickness=b.thickness, pillar_width=b.pillar_width,
                         target_size=tuple(scenario.targets["high"].size))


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
    object_size: tuple[float, float, float] | None = None  # measured (fit_box); None when not measured
    bar: bool = True  # the bar was seen on the pillars (bar_present)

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


def bridge_geometry(m: dict[str, np.ndarray], ap: Apparatus):
    """From the named markers (`identify_markers`): the deck's front and back along x, the y range
    between the pillars' inner faces, the bar's top (= the pillars' top) and the pillars' footprints."""
    pillars = np.vstack([m["pillar_left"], m["pillar_right"]])
    front = float(pillars[:, 0].mean()) + ap.marker_thickness / 2  # the patch stands proud of the face
    top = float(pillars[:, 2].mean() + ap.below_top)
    half = ap.pillar_width / 2  # each pillar marker is centred on its pillar's front face
    feet = {side: (front, float(m[f"pillar_{side}"][1] - half), front + ap.bridge_depth,
                   float(m[f"pillar_{side}"][1] + half)) for side in ("left", "right")}
    return (front, front + ap.bridge_depth), (feet["right"][3], feet["left"][1]), top, feet


def estimate_scene(markers: np.ndarray, apparatus: Apparatus, object_position: np.ndarray | None = None,
                   object_color: str | None = None, color_confidence: float = 0.0,
                   object_size: tuple[float, float, float] | None = None, bar: bool = True) -> SceneEstimate:
    """A scene from the triangulated markers (m) and, if seen, the object's centre, measured size and
    colour, and whether the bar was seen (`bar_present`).

    A target whose marker was not seen is missing from `targets` (and listed in `missing`); an object
    whose size was not measured has `object_size` None (nothing is assumed in its place).
    """
    m = identify_markers(markers)
    ap = apparatus
    deck, _, top, feet = bridge_geometry(m, ap)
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
    return SceneEstimate(
        bridge_position=(deck[0] + ap.bridge_depth / 2, float((m["pillar_left"][1] + m["pillar_right"][1]) / 2)),
        bar_top=top, bar_height=top - ap.bar_thickness, bridge_x=deck,
        targets=targets, object_position=obj, object_color=object_color, markers_seen=len(markers),
        object_color_confidence=color_confidence, pillars=feet, target_size=tuple(ap.target_size),
        object_size=None if obj is None or object_size is None else tuple(float(v) for v in object_size), bar=bar)


# ---------------------------------------------------------------- the object's box, measured


BOUNDARY_INSET_PX = 0.5  # a silhouette's boundary pixel centres lie on average half a pixel inside its edge


@dataclass(frozen=True)
class BoxFit:
    """The object's box as measured from its silhouettes: centre (x, y) on the table, extents (sx, sy,
    sz), and the RMS distance (px) of the silhouettes' boundary pixels from the fitted box's outline."""

    centre: tuple[float, float]
    size: tuple[float, float, float]
    rms_px: float


def box_corners(p: np.ndarray) -> np.ndarray:
    """The 8 corners (m) of an axis-aligned box standing on the table: p = (cx, cy, sx, sy, sz)."""
    cx, cy, sx, sy, sz = p
    return np.array([[cx + i * sx / 2, cy + j * sy / 2, k * sz] for i in (-1, 1) for j in (-1, 1) for k in (0, 1)])


def _inside_distance(points: np.ndarray, hull: np.ndarray) -> np.ndarray:
    """Signed distance (px) of `points` into the convex polygon `hull` (counter-clockwise or not):
    the smallest distance to an edge's line, positive inside."""
    a, b = hull, np.roll(hull, -1, axis=0)
    e = b - a
    n = np.c_[-e[:, 1], e[:, 0]] / np.linalg.norm(e, axis=1, keepdims=True).clip(1e-9)
    if np.sum(n * (hull.mean(axis=0) - a), axis=1).mean() < 0:
        n = -n  # normals point inwards
    return np.min(points @ n.T - np.sum(a * n, axis=1), axis=1)


def outline_residuals(cameras, outlines: list[np.ndarray], corners: np.ndarray,
                      edge_inset: bool = False) -> np.ndarray:
    """Per boundary pixel of each view's silhouette outline: its distance (px) into the convex outline of
    the box `corners` (8 x 3, m) projected into that view, minus the inset expected of a boundary pixel
    (0 on a perfect fit): BOUNDARY_INSET_PX, or with `edge_inset` that of the pixel's nearest edge.

    `edge_inset`: the twin renders point-sampled (a pixel is inside when its centre is), and a contour
    pixel is an inside pixel with a 4-neighbour outside, so on an edge of unit normal n it lies within
    max(|n_x|, |n_y|) px of the edge, on average half that: 0.5 px on an axis-aligned edge, 0.35 px on a
    diagonal one. A constant 0.5 px is right for the object's large, near axis-aligned silhouette; a
    marker 6-14 px across is a diamond of diagonal edges, where the constant biases its fitted depth."""
    out = []
    for cam, o in zip(cameras, outlines):
        uv = cam.project(corners).astype(np.float32)
        hull = cv2.convexHull(uv).reshape(-1, 2).astype(float)
        if not edge_inset:
            out.append(_inside_distance(o, hull) - BOUNDARY_INSET_PX)
            continue
        a, b = hull, np.roll(hull, -1, axis=0)
        e = b - a
        n = np.c_[-e[:, 1], e[:, 0]] / np.linalg.norm(e, axis=1, keepdims=True).clip(1e-9)
        if np.sum(n * (hull.mean(axis=0) - a), axis=1).mean() < 0:
            n = -n  # normals point inwards
        d = o @ n.T - np.sum(a * n, axis=1)
        k = np.argmin(d, axis=1)
        out.append(d[np.arange(len(o)), k] - 0.5 * np.abs(n).max(axis=1)[k])
    return np.concatenate(out)


def fit_box(cameras, outlines: list[np.ndarray], centre_guess, size_guess) -> BoxFit:
    """The axis-aligned box on the table whose projection's outline passes through each view's
    silhouette boundary (the object's size measured, not assumed).

    `cameras` are calibrated views (services.vision.stereo.PinholeCamera), `outlines` the boundary
    pixels of the object's silhouette in each (N x 2, pixel centres). Unknowns: the centre (x, y) and
    the extents (sx, sy, sz); the box stands on the table (its bottom at z = 0) and is not turned (the
    scenarios' objects are axis-aligned). Residual of a boundary pixel: its distance into the projected
    box's convex outline minus BOUNDARY_INSET_PX; a robust loss (soft L1, 1 px) so that a few noisy
    boundary pixels do not pull the box. Why a silhouette fit: from the rig's oblique view each
    silhouette is the hexagon of the front, side and top faces, so its corners fix depth, width and
    height separately (the blob's bounding box alone confuses a deeper box with a taller one), and the
    two views' outlines together triangulate where the box stands. VisionError when the fit does not
    converge or leaves an outline more than 1.5 px RMS from the box."""
    from scipy.optimize import least_squares

    from services.vision.errors import VisionError

    pts = [np.asarray(o, float).reshape(-1, 2) for o in outlines]
    if any(len(o) < 8 for o in pts):
        raise VisionError(f"the object's silhouette has too few boundary pixels ({[len(o) for o in pts]})")

    def residuals(p):
        return outline_residuals(cameras, pts, box_corners(p))

    x0 = np.array([*centre_guess[:2], *size_guess], float)
    lo = np.r_[x0[:2] - 0.05, 0.005, 0.005, 0.005]
    hi = np.r_[x0[:2] + 0.05, 0.30, 0.30, 0.30]
    r = least_squares(residuals, x0, bounds=(lo, hi), loss="soft_l1", f_scale=1.0, x_scale=0.01,
                      diff_step=1e-4)
    rms = float(np.sqrt(np.mean(residuals(r.x) ** 2)))
    if not r.success or rms > 1.5:
        raise VisionError(f"no box fits the object's silhouettes ({r.message}; {rms:.2f} px RMS)")
    return BoxFit((float(r.x[0]), float(r.x[1])), tuple(float(v) for v in r.x[2:]), rms)


def marker_half_extents(name: str, ap: Apparatus) -> tuple[float, float, float]:
    """Half extents (m) of a named marker's patch (`identify_markers` names): the pillars' stand on their
    front (-x) faces, the targets' lie on their top surfaces."""
    h, t = ap.marker_size / 2, ap.marker_thickness / 2
    return (t, h, h) if name.startswith("pillar") else (h, h, t)


def fit_marker(cameras, outlines: list[np.ndarray], centre_guess, half_extents) -> tuple[np.ndarray, float]:
    """(centre (m), RMS px) of the marker patch of known `half_extents` (an axis-aligned box) whose
    projected outline passes through each view's silhouette boundary (`outlines`, N x 2 pixel centres),
    started from the triangulated blob centroids (`centre_guess`).

    Why not the blob centroids (issue 11): the twin renders point-sampled (no MSAA), a marker is 6-14 px
    across, and its silhouette is the patch's face plus the side faces of its 1 mm thickness that each
    camera sees, which differ between the two views (each sees the sides facing it). The centroid of
    that silhouette is 0.1-0.5 px off the face centre's projection, differently in the two views: up to
    0.4 px of disparity error, 5 mm of depth along the line of sight to the low target's marker at 1.2 m.
    The fit projects the whole patch (face and sides) in both calibrated views, so each view's side faces
    are where the model puts them, and uses every boundary pixel rather than the area's first moment.
    Residuals as in `fit_box` (soft L1, 1 px scale) with each edge's own boundary inset
    (`outline_residuals`, edge_inset). VisionError when the fit fails, leaves an outline
    more than 1 px RMS off, or moves the centre more than 1 cm from the guess (not the same marker)."""
    from scipy.optimize import least_squares

    from services.vision.errors import VisionError

    pts = [np.asarray(o, float).reshape(-1, 2) for o in outlines]
    if any(len(o) < 6 for o in pts):
        raise VisionError(f"a marker's silhouette has too few boundary pixels ({[len(o) for o in pts]})")
    half = np.asarray(half_extents, float)
    signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)

    def residuals(c):
        return outline_residuals(cameras, pts, c + signs * half, edge_inset=True)

    x0 = np.asarray(centre_guess, float).reshape(3)
    r = least_squares(residuals, x0, bounds=(x0 - 0.02, x0 + 0.02), loss="soft_l1", f_scale=1.0,
                      x_scale=0.001, diff_step=1e-4)
    rms = float(np.sqrt(np.mean(residuals(r.x) ** 2)))
    if not r.success or rms > 1.0 or np.linalg.norm(r.x - x0) > 0.01:
        raise VisionError(f"no marker patch fits the silhouettes ({r.message}; {rms:.2f} px RMS, "
                          f"{1e3 * np.linalg.norm(r.x - x0):.1f} mm from the blobs' point)")
    return r.x, rms


# ---------------------------------------------------------------- is the bar there?


BAR_ALBEDO_RATIO = 0.55 / 0.30  # the bar's grey over the pillars' (the apparatus: twin.world BAR_RGB, PILLAR_RGB)
BAR_RATIO_TOLERANCE = 0.15  # relative; the table seen where the bar would be is 0.42 / 0.30 = 1.4 (-24 %)
BAR_SEEN_SHARE = 0.5  # the bar is there when more than half of its top face looks like the bar


def srgb_to_linear(v: np.ndarray) -> np.ndarray:
    """8-bit sRGB levels -> linear intensity in [0, 1] (the renderer writes sRGB)."""
    c = np.asarray(v, float) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def face_samples(lo, hi, z: float, inset: float = 0.01, n: tuple[int, int] = (6, 12)) -> np.ndarray:
    """A grid of points (m) on the horizontal face from (x0, y0) to (x1, y1) at height z, `inset` m in."""
    xs = np.linspace(lo[0] + inset, hi[0] - inset, n[0])
    ys = np.linspace(lo[1] + inset, hi[1] - inset, n[1])
    g = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    return np.c_[g, np.full(len(g), z)]


def _levels(cam, image: np.ndarray, points: np.ndarray, patch: int = 2) -> np.ndarray:
    """The mean grey level (linear) of a (2 patch + 1)^2 window around each point's pixel (NaN outside
    the image): averaging the window divides the image noise by its side."""
    uv = np.rint(cam.project(points)).astype(int)
    h, w = image.shape[:2]
    out = np.full(len(uv), np.nan)
    inside = (uv[:, 0] >= patch) & (uv[:, 0] < w - patch) & (uv[:, 1] >= patch) & (uv[:, 1] < h - patch)
    if not inside.any():
        return out
    # only the windows' pixels are converted (tracking judges the bar on every pair before the lift:
    # the whole image converted four times a pair cost ~30 ms of CPU)
    d = np.arange(-patch, patch + 1)
    rows = uv[inside, 1][:, None, None] + d[None, :, None]
    cols = uv[inside, 0][:, None, None] + d[None, None, :]
    grey = srgb_to_linear(image[rows, cols].astype(float).mean(axis=-1))
    out[inside] = grey.mean(axis=(1, 2))
    return out


def bar_in_view(cameras, images, scene: SceneEstimate) -> tuple[bool, float]:
    """`bar_present` where the scene estimate has the bridge (its deck, the pillars' inner faces, their
    top): whether the bar lies on the pillars in these images, which need not be the images the scene
    was estimated from (the demonstrator's bridge, services.vision.pipeline.DemonstrationTracker).
    NotVisible when the estimate has no pillars or neither view shows the bar's place."""
    if not {"left", "right"} <= scene.pillars.keys():
        raise NotVisible("the scene estimate has no pillars: the bar's place is unknown")
    left, right = scene.pillars["left"], scene.pillars["right"]
    return bar_present(cameras, images, scene.bridge_x, (right[3], left[1]), scene.bar_top, scene.pillars)


def bar_present(cameras, images, deck: tuple[float, float], span: tuple[float, float], bar_top: float,
                pillars: dict[str, tuple[float, float, float, float]]) -> tuple[bool, float]:
    """Whether the bar lies on the pillars, and the share of its top face that looks like it.

    Where the perceived pillars say the bar's top face would be (the deck from front to back, between
    the pillars' inner faces, at the pillars' top), each sample's linear grey level is compared with the
    pillar tops' (same height, same upward normal, so the same light falls on both): the bar's grey over
    the pillars' is BAR_ALBEDO_RATIO whatever the brightness, while the table seen there instead gives
    0.42 / 0.30 and the white targets more than 2.6. A sample is the bar's within BAR_RATIO_TOLERANCE;
    the bar is there when more than BAR_SEEN_SHARE of the samples over both views are."""
    (x0, x1), (ry, ly) = deck, span
    bar = face_samples((x0, ry), (x1, ly), bar_top)
    shares = []
    for cam, img in zip(cameras, images):
        ref = np.concatenate([_levels(cam, img, face_samples((p[0], p[1]), (p[2], p[3]), bar_top, 0.008, (4, 2)))
                              for p in pillars.values()])
        ref = float(np.nanmedian(ref)) if np.isfinite(ref).any() else np.nan
        lv = _levels(cam, img, bar)
        if not np.isfinite(ref) or ref <= 0 or not np.isfinite(lv).any():
            continue
        ok = np.abs(lv[np.isfinite(lv)] / ref / BAR_ALBEDO_RATIO - 1.0) <= BAR_RATIO_TOLERANCE
        shares.append(float(ok.mean()))
    if not shares:
        from services.vision.errors import NotVisible

        raise NotVisible("neither view shows where the bar would be")
    share = float(np.mean(shares))
    return share > BAR_SEEN_SHARE, share
