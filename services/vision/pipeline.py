"""The vision pipeline end to end: palette models, the scene from a first frame, a demonstration's verdicts.

What the tracking service runs, as plain functions over images so tests and benchmarks share it.
"""

from __future__ import annotations

import contextlib
import logging
from dataclasses import dataclass, replace

import cv2
import numpy as np

from services.vision.classify import Classification, ClassifierParams, StreamClassifier
from services.vision.observe import StereoObservation, StereoObserver
from services.vision.errors import VisionError
from services.vision.scene import (Apparatus, NotVisible, SceneEstimate, bar_in_view, estimate_scene,
                                   fit_box, fit_marker, identify_markers, marker_half_extents, object_color)
from services.vision.segmentation import Segmenter, model_from_rgb
from services.vision.stereo import StereoRig
from twin.scenario import COLORS as _OBJECT_PALETTE

log = logging.getLogger(__name__)

OBJECT_COLORS = tuple(_OBJECT_PALETTE)
"""The object colours vision reports: the twin's object palette, the one list cognition's CUE field uses too."""


def palette_segmenter(min_area: int = 4) -> Segmenter:
    """Models set per colour from the twin's palette (object colours, both glove sides, the markers).

    min_area 4 px: a 2 cm marker at 1.2 m is about 6 x 6 px at 640 x 480 and 3 x 3 px at 320 x 240.
    """
    from twin.scenario import COLORS, GLOVE_BACK, GLOVE_PALM, MARKER

    palette = dict(COLORS, palm=GLOVE_PALM, back=GLOVE_BACK, marker=MARKER)
    return Segmenter([model_from_rgb(n, c) for n, c in palette.items()], min_area=min_area)


def scene_from_frame(rig: StereoRig, segmenter: Segmenter, left: np.ndarray, right: np.ndarray,
                     apparatus: Apparatus, t: float = 0.0) -> SceneEstimate:
    """The scene from one stereo pair with the object at rest (NotVisible without the pillar markers).

    The object: its centre and size measured from its silhouettes in both views
    (services.vision.scene.fit_box, started from the triangulated blob and the apparatus's nominal
    size); its centre's z is then half its height (it stands on the table). When no box fits (the
    silhouette cut off or covered), the object is reported at its triangulated centre with no size,
    and the planner refuses to plan on it, naming the field. Whether the bar is there: from its top
    face's grey against the pillar tops' (services.vision.scene.bar_present)."""
    bl, br = segmenter.blobs(left), segmenter.blobs(right)
    color, share = object_color([bl, br], OBJECT_COLORS)
    targets = {"object": color} if color else {}
    obs = StereoObserver(rig, segmenter, targets).observe(t, left, right)
    position, size = obs.position("object") if color else None, None
    if position is not None:
        position, size = measure_object(rig, segmenter, (left, right), (bl, br), color, position,
                                        apparatus.object_size)
    markers = refine_markers(rig, segmenter, (left, right), (obs.blobs_left, obs.blobs_right), obs.markers, apparatus)
    scene = estimate_scene(markers, apparatus, position, color, share, size)  # NotVisible without markers
    with contextlib.suppress(VisionError):  # the bar's place not in view: taken as there (the robot's own bridge)
        scene = replace(scene, bar=bar_in_view([rig.left, rig.right], [left, right], scene)[0])
    return scene


def measure_object(rig: StereoRig, segmenter: Segmenter, images, blobs, color: str, position,
                   nominal) -> tuple[np.ndarray, tuple[float, float, float] | None]:
    """(centre, size) of the `color` object at rest, measured from its silhouettes in both views
    (services.vision.scene.fit_box, started from the triangulated `position` and the `nominal` size);
    the centre's z is half the measured height (it stands on the table). When no box fits (the silhouette
    cut off or covered, or the colour missing from a view), the triangulated `position` and no size
    (None): an unmeasured size is never replaced by the nominal one."""
    if not all(b.get(color) for b in blobs):
        return np.asarray(position, float), None
    try:
        outlines = [silhouette_outline(segmenter, img, color, b[color][0].bbox) for img, b in zip(images, blobs)]
        box = fit_box([rig.left, rig.right], outlines, np.asarray(position)[:2], nominal)
    except VisionError as exc:
        log.info("the %s object's size was not measured: %s", color, exc)
        return np.asarray(position, float), None
    return np.array([*box.centre, box.size[2] / 2]), box.size


MARKER_MATCH_PX = 2.0  # a marker point reprojects within this of the blob centroids it was triangulated from


def refine_markers(rig: StereoRig, segmenter: Segmenter, images, blobs, markers: np.ndarray,
                   apparatus: Apparatus, marker: str = "marker") -> np.ndarray:
    """The triangulated marker points (M x 3, m) refined by fitting each named marker's known patch to its
    silhouettes in both views (services.vision.scene.fit_marker; why: its docstring). A marker whose
    blobs are not found again, or whose fit fails, keeps its triangulated point; markers that cannot be
    named (no pillar pair) are returned as they are, for estimate_scene to refuse."""
    markers = np.asarray(markers, float).reshape(-1, 3)
    try:
        named = identify_markers(markers)
    except NotVisible:
        return markers
    out = markers.copy()
    cams = (rig.left, rig.right)
    for name, point in named.items():
        row = int(np.argmin(np.linalg.norm(markers - point, axis=1)))
        outlines = []
        for cam, image, b in zip(cams, images, blobs):
            found = b.get(marker, [])
            uv = cam.project(point[None])[0]
            near = [bl for bl in found if np.hypot(*np.subtract(bl.centroid, uv)) <= MARKER_MATCH_PX]
            if not near:
                break
            try:
                outlines.append(silhouette_outline(segmenter, image, marker, near[0].bbox))
            except VisionError:
                break
        if len(outlines) < 2:
            continue
        try:
            out[row], _ = fit_marker(cams, outlines, point, marker_half_extents(name, apparatus))
        except VisionError as exc:
            log.debug("marker %s kept at its blobs' point: %s", name, exc)
    return out


def silhouette_outline(segmenter: Segmenter, image: np.ndarray, color: str, bbox) -> np.ndarray:
    """The boundary pixels (N x 2, x, y) of the largest region of `color` in and just around `bbox`, from
    the raw labels: the cleaned blob's opening shaves about a pixel off the silhouette's thin corners
    (2-3 mm of the object's size)."""
    x, y, w, h = bbox
    x0, y0 = max(0, x - 3), max(0, y - 3)
    labels, _ = segmenter.labels(image[y0:y + h + 3, x0:x + w + 3])
    k = [m.name for m in segmenter.models].index(color) + 1
    mask = (labels == k).astype(np.uint8)
    n, cc, stats, _ = cv2.connectedComponentsWithStats(mask)
    if n < 2:
        raise VisionError(f"no {color} pixels around the object's blob")
    mask = (cc == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))).astype(np.uint8)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    return max(contours, key=len).reshape(-1, 2).astype(float) + [x0, y0]


@dataclass
class DemonstrationTracker:
    """Feeds stereo frames of one demonstration and classifies it on demand, at a constant cost per frame
    (services.vision.classify.StreamClassifier keeps the rules' state, not the frames).

    `bar`: whether the bar lay on the pillars for the demonstrator (None until judged): judged on every
    pair before the lift in which the object is in view (services.vision.scene.bar_in_view), and kept
    after. The demonstrator's bridge is set before the act and stays for its length (twin.demonstrator);
    judging only up to the lift keeps the carried object and the hand, which pass over the bar's top face
    in AT, out of the judgement, and a pair without the object (experiment 2's occluder, which may cover
    the bar's place too) is not judged.
    The robot's own bridge is the scene's (`scene.bar`, seen before the demonstration): where the two
    differ, the demonstrator's means are not the robot's (paper section 4, experiment 3)."""

    rig: StereoRig
    segmenter: Segmenter
    scene: SceneEstimate
    apparatus: Apparatus
    params: ClassifierParams = ClassifierParams()

    def __post_init__(self) -> None:
        targets = {"palm": "palm", "back": "back"}
        if self.scene.object_color:
            targets["object"] = self.scene.object_color
        self.observer = StereoObserver(self.rig, self.segmenter, targets)
        self.reset()

    def reset(self) -> None:
        self.observer.reset()
        self.stream = StreamClassifier(self.scene, self.object_height, self.params)
        self.bar: bool | None = None

    @property
    def object_height(self) -> float:
        """The object's height as measured in the scene (the apparatus's nominal one when not measured)."""
        size = self.scene.object_size
        return float(size[2]) if size is not None else float(self.apparatus.object_size[2])

    def add(self, t: float, left: np.ndarray, right: np.ndarray) -> StereoObservation:
        obs = self.observer.observe(t, left, right)
        if not self.stream.lifted and obs.position("object") is not None:
            with contextlib.suppress(VisionError):  # the bar's place not in view: judged on a later pair
                self.bar, _ = bar_in_view([self.rig.left, self.rig.right], [left, right], self.scene)
        self.stream.add(obs)
        return obs

    def classify(self) -> Classification:
        return self.stream.result()
